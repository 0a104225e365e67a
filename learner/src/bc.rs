//! Behaviour cloning: cross-entropy of the demonstrated action under the current policy, on
//! rows sampled uniformly with replacement (docs/METHOD.md 1.3).

use candle_core::{D, Tensor};
use candle_nn::ops::log_softmax;
use headstart_policy::Network;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::error::LearnerError;

/// A batch of demonstrated (observation, action) rows.
#[derive(Debug, Clone, PartialEq)]
pub struct BcBatch {
    /// `[B * obs_len]` u8.
    pub obs: Vec<u8>,
    pub actions: Vec<u8>,
}

/// The seed of BC step `step` (counted over the whole run, pre-training included) of a run
/// seeded with `run_seed`. The learner role sends it with each `SampleDemos`; the serial
/// mode samples its own copy of the demos table with it, so both draw the same rows.
pub fn bc_sample_seed(run_seed: u64, step: u64) -> u64 {
    run_seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ step
}

/// An online episode that finished during a serial rollout: the fields an actor submits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FinishedEpisode {
    /// Level the episode was played on.
    pub level_seed: u64,
    /// `[steps * obs_len]` u8, the observation each action was taken at.
    pub observations: Vec<u8>,
    pub actions: Vec<u8>,
    pub rewards: Vec<f32>,
    pub terminated: bool,
    /// Cut by the time limit (and not terminated on that step).
    pub truncated: bool,
}

/// The demos table of a serial run, doing what the buffer server's table does for the
/// service: BC rows drawn from a per-step seed, and every update's finished episodes
/// ranked in before that update's BC.
pub trait DemoBuffer {
    /// Rows available (0 means BC cannot run).
    fn num_rows(&self) -> usize;
    /// Bytes per observation.
    fn obs_len(&self) -> usize;
    /// `batch_size` rows drawn from `seed` (what `SampleDemos { seed }` returns).
    fn sample_seeded(&mut self, batch_size: usize, seed: u64) -> Result<BcBatch, LearnerError>;
    /// The episodes that finished while policy version `version` acted, in the order the
    /// run saw them (step, then env slot); the buffer applies its own canonical order.
    fn add_online(
        &mut self,
        version: u64,
        episodes: Vec<FinishedEpisode>,
    ) -> Result<(), LearnerError>;
}

/// BC steps on a [`DemoBuffer`]: step `k` of the run draws its rows with
/// [`bc_sample_seed`]`(run_seed, k)`, as the learner role's `SampleDemos` calls do.
pub struct SeededSteps<'a> {
    buffer: &'a mut dyn DemoBuffer,
    run_seed: u64,
    next_step: u64,
}

impl<'a> SeededSteps<'a> {
    /// Steps numbered from `first_step` (the learner's `bc_steps` counter).
    pub fn new(buffer: &'a mut dyn DemoBuffer, run_seed: u64, first_step: u64) -> Self {
        Self {
            buffer,
            run_seed,
            next_step: first_step,
        }
    }
}

impl DemoSource for SeededSteps<'_> {
    fn num_rows(&self) -> usize {
        self.buffer.num_rows()
    }

    fn obs_len(&self) -> usize {
        self.buffer.obs_len()
    }

    /// Draws from the step's own seed; `rng` (the learner's) is not used, as with rows
    /// fetched from a server.
    fn sample(&mut self, batch_size: usize, _rng: &mut Pcg64) -> Result<BcBatch, LearnerError> {
        let seed = bc_sample_seed(self.run_seed, self.next_step);
        self.next_step += 1;
        self.buffer.sample_seeded(batch_size, seed)
    }
}

/// Where BC rows come from: an in-memory table, rows fetched from the buffer server, or a
/// [`DemoBuffer`] through [`SeededSteps`].
pub trait DemoSource {
    /// Rows available (0 means BC cannot run).
    fn num_rows(&self) -> usize;
    /// Bytes per observation.
    fn obs_len(&self) -> usize;
    /// `batch_size` rows drawn uniformly over rows, with replacement, using `rng`.
    fn sample(&mut self, batch_size: usize, rng: &mut Pcg64) -> Result<BcBatch, LearnerError>;
}

/// Rows of (observation, action) held in memory.
#[derive(Debug, Clone, Default)]
pub struct DemoRows {
    obs_len: usize,
    obs: Vec<u8>,
    actions: Vec<u8>,
}

impl DemoRows {
    /// A table of `actions.len()` rows; `obs` holds them back to back.
    pub fn new(obs_len: usize, obs: Vec<u8>, actions: Vec<u8>) -> Result<Self, LearnerError> {
        if obs_len == 0 || obs.len() != actions.len() * obs_len {
            return Err(LearnerError::Demos(format!(
                "{} observation bytes do not make {} rows of {obs_len} bytes",
                obs.len(),
                actions.len()
            )));
        }
        Ok(Self {
            obs_len,
            obs,
            actions,
        })
    }

    pub fn actions(&self) -> &[u8] {
        &self.actions
    }
}

impl DemoSource for DemoRows {
    fn num_rows(&self) -> usize {
        self.actions.len()
    }

    fn obs_len(&self) -> usize {
        self.obs_len
    }

    fn sample(&mut self, batch_size: usize, rng: &mut Pcg64) -> Result<BcBatch, LearnerError> {
        let rows = self.actions.len();
        if rows == 0 {
            return Err(LearnerError::Demos("the demo table is empty".into()));
        }
        let mut batch = BcBatch {
            obs: Vec::with_capacity(batch_size * self.obs_len),
            actions: Vec::with_capacity(batch_size),
        };
        for _ in 0..batch_size {
            // np.random.choice(range(index), batch): uniform over rows, with replacement.
            let i = rng.random_range(0..rows);
            batch
                .obs
                .extend_from_slice(&self.obs[i * self.obs_len..(i + 1) * self.obs_len]);
            batch.actions.push(self.actions[i]);
        }
        Ok(batch)
    }
}

/// A fixed table: rows drawn uniformly from `seed`; online episodes are not ranked in
/// (the serial mode uses the buffer server's RAPID table instead).
impl DemoBuffer for DemoRows {
    fn num_rows(&self) -> usize {
        self.actions.len()
    }

    fn obs_len(&self) -> usize {
        self.obs_len
    }

    fn sample_seeded(&mut self, batch_size: usize, seed: u64) -> Result<BcBatch, LearnerError> {
        DemoSource::sample(self, batch_size, &mut Pcg64::seed_from_u64(seed))
    }

    fn add_online(&mut self, _: u64, _: Vec<FinishedEpisode>) -> Result<(), LearnerError> {
        Ok(())
    }
}

/// Mean negative log-likelihood of `actions` (`[B]` u32) under the policy at `obs`.
pub fn bc_loss(net: &Network, obs: &Tensor, actions: &Tensor) -> Result<Tensor, LearnerError> {
    let logp_all = log_softmax(&net.logits(obs)?, D::Minus1)?;
    let logp = logp_all.gather(&actions.unsqueeze(1)?, 1)?.squeeze(1)?;
    Ok(logp.mean_all()?.neg()?)
}
