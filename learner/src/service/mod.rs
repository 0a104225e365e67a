//! The learner role of a distributed run (docs/ARCHITECTURE.md, "The cycle"): publishes
//! version 0, then per update takes the rollout batch of the current version from the
//! buffer server (`NextRollout`), runs the PPO epochs, then `bc_batches` BC steps on rows
//! sampled from the server's demos table, and publishes version v+1. Optional BC
//! pre-training runs before version 0 is published.
//!
//! With a run dir every update appends its row to `metrics.jsonl`, then writes
//! `checkpoints/latest.safetensors`, then publishes: the server never serves a version the
//! checkpoint is behind. A learner started on a run dir with a checkpoint resumes from it
//! (`fresh`: starts over) and drops the rows written after it ([`checkpoints`]).
//!
//! A lost server (a failed call, or one that no longer serves this learner's version after
//! a restart) is reconnected with backoff ([`link`]); the learner then publishes its
//! weights again under the same version, so that the run's versions, and the actors'
//! rollouts on them, are those of a run without the fault ([`versions`]).
//!
//! Shaped like the actor's service: [`run`] with a shutdown token and an optional channel of
//! [`LearnerEvent`]s. Work that needs another role's crate (the BC-only evaluation plays
//! envs as an actor does; a collection writes datasets as the buffer server does) comes in
//! as [`Hooks`], so this crate imports neither.

mod batch;
mod checkpoints;
mod demos;
mod error;
mod events;
mod link;
mod publish;
mod versions;

use std::future::Future;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::time::Instant;

use candle_core::Device;
use headstart_proto::client::Client;
use headstart_proto::v1::NextRolloutRequest;
use serde_json::{Map, Value};
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

pub use batch::{rollout_from_batch, rollout_steps};
pub use demos::Prefetched;
pub use error::{HookError, ServiceError};
pub use events::{Collected, LearnerEvent, PhaseMs, UpdateRow, to_line};

use crate::bebold::BeBold;
use crate::metrics::MetricsLog;
use crate::{Learner, LearnerConfig};
use checkpoints::Checkpoints;
use demos::{bc_phase, fetch_demos};
use link::Link;
use publish::{Blob, publish, publish_blob};
use versions::{Run, ensure_served, first_version};

/// What the learner role runs with.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceConfig {
    /// `grpc://HOST:PORT` of the buffer server.
    pub server: String,
    /// Bearer token for the server's write calls, and TLS settings.
    pub client: headstart_proto::client::ClientOptions,
    /// The network, PPO and BC settings, and the run seed.
    pub learner: LearnerConfig,
    /// Frames per PPO update over all actors.
    pub steps_per_update: usize,
    /// Stop after this many updates.
    pub updates: Option<u64>,
    /// Stop once this many frames were trained on.
    pub max_frames: u64,
    /// How long one NextRollout waits for missing actors before taking what is there.
    pub rollout_timeout_ms: u32,
    /// Sync mode: never train on a partial batch; after the timeout, ask again (missing
    /// actors are restarted by a supervisor). Keeps a run with faults a function of its seed.
    pub require_full_batches: bool,
    /// Where `metrics.jsonl` and `checkpoints/latest.safetensors` go (None: nowhere).
    pub run_dir: Option<PathBuf>,
    /// Start over even if the run dir holds a checkpoint.
    pub fresh: bool,
    /// BeBold intrinsic reward of this weight: PPO learns from (r + c r_int) / (1 + c).
    pub bebold: Option<f32>,
}

/// A boxed future that may borrow (the service runs on one thread: no `Send`).
pub type HookFuture<'a, T> = Pin<Box<dyn Future<Output = Result<T, HookError>> + 'a>>;

/// The BC-only evaluation after pre-training.
pub trait PretrainEvaluator {
    /// The `pretrain_eval` row of `learner`'s policy as `version` after `pretrain_steps`
    /// BC steps; written to `metrics.jsonl` before the first update's row.
    fn evaluate<'a>(
        &'a self,
        learner: &'a Learner,
        version: u64,
        pretrain_steps: usize,
    ) -> HookFuture<'a, Map<String, Value>>;
}

/// A collection (`headstart collect`): exports of the server's demos table at training
/// returns.
pub trait Collection {
    /// A resumed learner, `metrics` its rows as kept: what they show was exported already.
    fn resumed(&mut self, metrics: &Path) -> Result<(), HookError>;

    /// After an update's row is known, before it is written and its version published:
    /// the exports it made due.
    fn after_update<'a>(
        &'a mut self,
        client: &'a mut Client,
        row: &'a UpdateRow,
    ) -> HookFuture<'a, Vec<Collected>>;
}

/// What the binary plugs in (see the module doc).
#[derive(Default)]
pub struct Hooks {
    pub pretrain_eval: Option<Box<dyn PretrainEvaluator>>,
    pub collection: Option<Box<dyn Collection>>,
}

pub type Events = Option<mpsc::UnboundedSender<LearnerEvent>>;

fn emit(events: &Events, event: LearnerEvent) {
    if let Some(tx) = events {
        let _ = tx.send(event);
    }
}

/// Runs the learner until `shutdown` is cancelled or its update or frame limit is reached,
/// reporting progress on `events`.
pub async fn run(
    config: ServiceConfig,
    mut hooks: Hooks,
    shutdown: CancellationToken,
    events: Events,
) -> Result<(), ServiceError> {
    let checkpoints = match &config.run_dir {
        Some(dir) => Some(Checkpoints::in_run_dir(dir)?),
        None => None,
    };
    let resumed = match &checkpoints {
        Some(c) if c.path.exists() && config.fresh => {
            // Gone now, not at the first update: a restart before that must not resume it.
            std::fs::remove_file(&c.path)
                .map_err(ServiceError::io(format!("removing {}", c.path.display())))?;
            None
        }
        Some(c) if c.path.exists() => Some(c.load(&config.learner)?),
        _ => None,
    };
    let mut metrics = match &config.run_dir {
        Some(dir) => Some(MetricsLog::open(
            dir,
            resumed.as_ref().map(|(l, _)| l.counters().updates),
        )?),
        None => None,
    };
    let mut bebold = config.bebold.map(BeBold::new);
    if let (Some(collection), Some(dir), Some(_)) =
        (hooks.collection.as_mut(), &config.run_dir, &resumed)
    {
        collection
            .resumed(&dir.join("metrics.jsonl"))
            .map_err(|source| ServiceError::Hook {
                what: "reading the collection's progress",
                source,
            })?;
    }
    let Some(mut link) = Link::connect(&config.server, &config.client, &shutdown).await? else {
        return Ok(());
    };
    emit(
        &events,
        LearnerEvent::Connected {
            server: config.server.clone(),
        },
    );
    let Some(stats) = link.stats().await? else {
        return Ok(());
    };
    let pretrain_steps = config.learner.bc.pretrain_steps;
    let (mut learner, mut run) = match resumed {
        Some((learner, saved)) => {
            let counters = learner.counters();
            let run = Run {
                version: first_version(Some(saved.version), &stats),
                wall_before: saved.wall_s,
                started: Instant::now(),
                checkpoints,
                solved: saved.solved,
            };
            tracing::info!(
                checkpoint_version = saved.version,
                version = run.version,
                updates = counters.updates,
                frames = counters.frames,
                "resuming from the checkpoint"
            );
            emit(
                &events,
                LearnerEvent::Resumed {
                    version: run.version,
                    checkpoint_version: saved.version,
                    update: counters.updates,
                    frames: counters.frames,
                    bc_steps: counters.bc_steps,
                },
            );
            (learner, run)
        }
        None => {
            let mut learner = Learner::new(config.learner.clone(), &Device::Cpu)?;
            let run = Run {
                version: first_version(None, &stats),
                wall_before: 0.0,
                started: Instant::now(),
                checkpoints,
                solved: Default::default(),
            };
            if pretrain_steps > 0 {
                let (back, loss) = tokio::select! {
                    pretrained = bc_phase(&mut link, learner, pretrain_steps) => pretrained?,
                    // Pre-training takes thousands of steps: a stop request must not wait for them.
                    _ = shutdown.cancelled() => return Ok(()),
                };
                learner = back;
                let bc_loss = loss.ok_or(ServiceError::NoDemos)?;
                emit(
                    &events,
                    LearnerEvent::Pretrained {
                        steps: pretrain_steps,
                        bc_loss,
                    },
                );
                if let Some(evaluator) = &hooks.pretrain_eval {
                    let evaluated = evaluator.evaluate(&learner, run.version, pretrain_steps);
                    let mut row = tokio::select! {
                        row = evaluated => row.map_err(|source| ServiceError::Hook {
                            what: "the BC-only evaluation after pre-training",
                            source,
                        })?,
                        _ = shutdown.cancelled() => return Ok(()),
                    };
                    row.remove("event");
                    let event = LearnerEvent::PretrainEval(row);
                    if let Some(log) = metrics.as_mut() {
                        log.append(&event)?;
                    }
                    emit(&events, event);
                }
            }
            (learner, run)
        }
    };
    run.checkpoint(&learner)?;
    let Some((version, weights_sha256)) = publish(&mut link, &learner, run.version).await? else {
        return Ok(());
    };
    emit(
        &events,
        LearnerEvent::Published {
            version,
            weights_sha256,
        },
    );
    let spec = config.learner.spec.clone();
    let bc_batches = config.learner.bc.bc_batches;
    // The version the server last acknowledged publishing, until the loop checks it.
    let mut confirmed = Some(version);
    loop {
        let counters = learner.counters();
        if config.updates.is_some_and(|n| counters.updates >= n)
            || counters.frames >= config.max_frames
        {
            break;
        }
        // Where an update's wall time goes, reported per row (`phase_ms`).
        let waiting_since = Instant::now();
        // Right after the server acknowledged publishing this version, it serves it: the
        // check (a Stats call) is for every other way into this point (a first or a lost
        // publish, a reconnect, a rollout timeout).
        if confirmed.take() != Some(run.version) {
            let served = tokio::select! {
                served = ensure_served(&mut link, &learner, &mut run, &events) => served?,
                _ = shutdown.cancelled() => break,
            };
            if served.is_none() {
                break;
            }
        }
        tracing::debug!(version = run.version, "weights served");
        let request = NextRolloutRequest {
            version: run.version,
            steps: config.steps_per_update as u32,
            timeout_ms: config.rollout_timeout_ms,
            require_full: config.require_full_batches,
        };
        let mut next_rollout = |mut c: Client| async move { c.next_rollout(request).await };
        let batch = tokio::select! {
            reply = link.once("NextRollout", &mut next_rollout) => reply?,
            _ = shutdown.cancelled() => break,
        };
        let Some(batch) = batch else {
            // Not made again as it is: a restarted server has lost this version's weights
            // and rollouts, which ensure_served, at the top of the loop, sees to.
            if !link.reconnect().await? {
                break;
            }
            continue;
        };
        if batch.chunks.is_empty() {
            tracing::warn!(
                version = run.version,
                "no whole batch arrived before the timeout; waiting again"
            );
            continue;
        }
        let rollout_wait = waiting_since.elapsed();
        tracing::debug!(version = run.version, "rollout batch received");
        let ppo_since = Instant::now();
        let mut rollout = rollout_from_batch(&batch, spec.obs_len())?;
        for chunk in &batch.chunks {
            run.solved.observe_steps(&chunk.level_seeds, &chunk.rewards);
        }
        let intrinsic_mean = bebold.as_mut().map(|b| b.shape(&mut rollout));
        let first_bc_step = learner.counters().bc_steps;
        let ppo = tokio::task::spawn_blocking(move || {
            let stats = learner.ppo_update(&rollout);
            (learner, stats)
        });
        // This update's BC rows depend only on the BC steps' seeds and on the demos table as
        // this version's commit left it (done before NextRollout answered), not on the PPO
        // result: they are fetched while PPO runs, and so are the server's stats for this
        // update's row (in sync mode nothing reaches the server until the next version).
        let prefetch = async {
            let demos = if bc_batches == 0 {
                None
            } else {
                fetch_demos(&mut link, &config.learner, first_bc_step, bc_batches).await?
            };
            Ok::<_, ServiceError>((demos, link.stats().await?))
        };
        let (ppo, prefetched) = tokio::join!(ppo, prefetch);
        let (back, stats) = ppo?;
        learner = back;
        let stats = stats?;
        let (demos, server) = prefetched?;
        let Some(server) = server else {
            return Ok(());
        };
        let ppo_time = ppo_since.elapsed();
        let bc_since = Instant::now();
        let (back, bc_loss) = match demos {
            Some(mut demos) => {
                let (back, loss) = tokio::task::spawn_blocking(move || {
                    let loss = learner.bc_steps(&mut demos, bc_batches);
                    (learner, loss)
                })
                .await?;
                (back, Some(loss?))
            }
            None => (learner, None),
        };
        learner = back;
        let bc_time = bc_since.elapsed();
        let trained_on = run.version;
        run.version += 1;
        let blob = Blob::of(&learner, run.version)?;
        let after = learner.counters();
        let lags: Vec<u64> = batch
            .chunks
            .iter()
            .map(|c| trained_on.saturating_sub(c.policy_version))
            .collect();
        let evaluation = server.latest_evaluation.as_ref();
        let steps = rollout_steps(&batch);
        let row = UpdateRow {
            update: after.updates,
            policy_version: trained_on,
            published: run.version,
            frames: after.frames,
            chunks: batch.chunks.len(),
            steps,
            timed_out: batch.timed_out,
            dropped_stale: batch.dropped_stale,
            policy_lag_min: lags.iter().min().copied(),
            policy_lag_avg: lags.iter().sum::<u64>() as f64 / lags.len() as f64,
            policy_lag_max: lags.iter().max().copied(),
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            behaviour_kl: crate::metrics::finite(stats.behaviour_kl),
            clipfrac: stats.clipfrac,
            explained_variance: crate::metrics::finite(stats.explained_variance),
            bc_loss,
            bc_steps: after.bc_steps,
            intrinsic_mean,
            return_mean100: server.return_mean100,
            levels_solved: run.solved.len(),
            success_rate100: server.success_rate100,
            episodes_in_window: server.episodes_in_window,
            episodes_total: server.episodes_total,
            demo_rows: server.demo_rows,
            actors_alive: server.actors_alive,
            server_frames: server.frames,
            fps: steps as f64 / waiting_since.elapsed().as_secs_f64(),
            wall_s: run.wall_s(),
            weights_sha256: blob.sha256.clone(),
            backend: learner.backend(),
            phase_ms: PhaseMs {
                rollout_wait: rollout_wait.as_secs_f64() * 1e3,
                ppo: ppo_time.as_secs_f64() * 1e3,
                bc: bc_time.as_secs_f64() * 1e3,
            },
            test_return: evaluation.map(|e| e.mean_return),
            test_success: evaluation.map(|e| e.success_rate),
            test_policy_version: evaluation.map(|e| e.policy_version),
        };
        // A collection's exports come first: the table is as this update's BC sampled it
        // (the next commit waits for the next NextRollout), and a crash before the row
        // makes the resumed learner export again.
        let collected = match hooks.collection.as_mut() {
            Some(collection) => collection
                .after_update(&mut link.client, &row)
                .await
                .map_err(|source| ServiceError::Hook {
                    what: "the collection's export",
                    source,
                })?,
            None => Vec::new(),
        };
        let event = LearnerEvent::Update(Box::new(row));
        // Row, then checkpoint, then publish: a crash between any two leaves a checkpoint
        // that the rows past it are dropped against, and no served version ahead of it.
        if let Some(log) = metrics.as_mut() {
            log.append(&event)?;
        }
        run.checkpoint(&learner)?;
        let Some((acknowledged, _)) = publish_blob(&mut link, blob).await? else {
            return Ok(());
        };
        confirmed = Some(acknowledged);
        emit(&events, event);
        for collected in collected {
            emit(&events, LearnerEvent::Collected(collected));
        }
    }
    // A stop between updates: the state is the last checkpoint's, with the time trained.
    run.final_checkpoint(&learner)?;
    let counters = learner.counters();
    emit(
        &events,
        LearnerEvent::Stopped {
            updates: counters.updates,
            frames: counters.frames,
            bc_steps: counters.bc_steps,
            version: run.version,
        },
    );
    Ok(())
}
