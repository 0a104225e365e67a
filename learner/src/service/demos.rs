//! The learner's BC rows: fetched from the buffer server's demos table (SampleDemos, one
//! seed per BC step) and handed to the learner as a [`DemoSource`], for the BC steps after
//! each update and for pre-training.

use std::collections::VecDeque;

use headstart_proto::v1::SampleDemosRequest;
use rand_pcg::Pcg64;
use tonic::Code;

use super::error::ServiceError;
use super::link::Link;
use crate::{BcBatch, DemoSource, Learner, LearnerConfig, LearnerError};

/// Largest SampleDemos reply the learner asks for: draws are grouped into calls up to this
/// size (MiniGrid: a whole update's 5 x 256 rows, or a pre-training group of 100, per call).
const SAMPLE_REPLY_BYTES: usize = 8 << 20;

/// Pre-training fetches and trains on this many BC steps' rows at a time, so memory stays
/// small.
const PRETRAIN_GROUP: usize = 100;

/// `count` BC batches from the server's demos table; None when the table is empty (or on
/// shutdown while the server is away).
pub async fn fetch_demos(
    link: &mut Link,
    config: &LearnerConfig,
    first_step: u64,
    count: usize,
) -> Result<Option<Prefetched>, ServiceError> {
    let (batch_size, obs_len) = (config.bc.batch_size, config.spec.obs_len());
    let per_call = (SAMPLE_REPLY_BYTES / (batch_size * (obs_len + 1)).max(1)).max(1);
    // One seed per BC step, from the run seed and the BC step count (checkpointed): the
    // draws are reproducible, across a resume too.
    let seeds: Vec<u64> = (0..count as u64)
        .map(|k| crate::bc::bc_sample_seed(config.seed, first_step + k))
        .collect();
    let mut batches = Vec::with_capacity(count);
    for group in seeds.chunks(per_call) {
        let request = SampleDemosRequest {
            batch_size: batch_size as u32,
            seeds: group.to_vec(),
            ..Default::default()
        };
        let reply = link
            .call("SampleDemos", |mut c| {
                let request = request.clone();
                async move {
                    match c.sample_demos(request).await {
                        // An empty table is an answer, not a failure.
                        Err(status) if status.code() == Code::FailedPrecondition => {
                            Ok(tonic::Response::new(None))
                        }
                        other => other.map(|r| r.map(Some)),
                    }
                }
            })
            .await?;
        let Some(Some(reply)) = reply else {
            return Ok(None);
        };
        if reply.actions.len() != group.len() * batch_size
            || reply.observations.len() != reply.actions.len() * obs_len
        {
            return Err(ServiceError::Reply {
                call: "SampleDemos",
                reason: format!(
                    "{} rows ({} observation bytes) for {} draws of {batch_size} rows of {obs_len} bytes",
                    reply.actions.len(),
                    reply.observations.len(),
                    group.len()
                ),
            });
        }
        for (obs, actions) in reply
            .observations
            .chunks(batch_size * obs_len)
            .zip(reply.actions.chunks(batch_size))
        {
            batches.push(BcBatch {
                obs: obs.to_vec(),
                actions: actions.to_vec(),
            });
        }
    }
    Ok(Some(Prefetched::new(obs_len, batches)))
}

/// Runs `steps` BC steps on fetched rows, [`PRETRAIN_GROUP`] at a time; returns the mean
/// loss, or None when the demos table is empty.
pub async fn bc_phase(
    link: &mut Link,
    mut learner: Learner,
    steps: usize,
) -> Result<(Learner, Option<f64>), ServiceError> {
    let mut total = 0.0;
    let mut done = 0;
    while done < steps {
        let group = (steps - done).min(PRETRAIN_GROUP);
        let first = learner.counters().bc_steps;
        let Some(mut demos) = fetch_demos(link, learner.config(), first, group).await? else {
            return Ok((learner, None));
        };
        let (back, loss) = tokio::task::spawn_blocking(move || {
            let loss = learner.bc_steps(&mut demos, group);
            (learner, loss)
        })
        .await?;
        learner = back;
        total += loss? * group as f64;
        done += group;
    }
    Ok((learner, (steps > 0).then(|| total / steps as f64)))
}

/// BC batches fetched ahead from the server, handed out in order.
pub struct Prefetched {
    obs_len: usize,
    batches: VecDeque<BcBatch>,
}

impl Prefetched {
    pub fn new(obs_len: usize, batches: Vec<BcBatch>) -> Self {
        Self {
            obs_len,
            batches: batches.into(),
        }
    }
}

impl DemoSource for Prefetched {
    fn num_rows(&self) -> usize {
        self.batches.front().map_or(0, |b| b.actions.len())
    }

    fn obs_len(&self) -> usize {
        self.obs_len
    }

    /// The next fetched batch (the server drew it with a seed from the learner's run seed,
    /// so `rng` is not needed here).
    fn sample(&mut self, batch_size: usize, _rng: &mut Pcg64) -> Result<BcBatch, LearnerError> {
        let batch = self
            .batches
            .pop_front()
            .ok_or_else(|| LearnerError::Demos("no fetched BC batch left".into()))?;
        if batch.actions.len() != batch_size || batch.obs.len() != batch_size * self.obs_len {
            return Err(LearnerError::Demos(format!(
                "fetched batch of {} rows ({} obs bytes), expected {batch_size}",
                batch.actions.len(),
                batch.obs.len()
            )));
        }
        Ok(batch)
    }
}
