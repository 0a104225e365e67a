//! Behaviour cloning: cross-entropy of the demonstrated action under the current policy, on
//! rows sampled uniformly with replacement (spec/method.md 1.3).

use candle_core::{D, Tensor};
use candle_nn::ops::log_softmax;
use headstart_policy::Network;
use rand::Rng;
use rand_pcg::Pcg64;

use crate::error::LearnerError;

/// A batch of demonstrated (observation, action) rows.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoBatch {
    /// `[B * obs_len]` u8.
    pub obs: Vec<u8>,
    pub actions: Vec<u8>,
}

/// Where BC rows come from: an in-memory table here, later the buffer server's `demos` table.
pub trait DemoSource {
    /// Rows available (0 means BC cannot run).
    fn num_rows(&self) -> usize;
    /// Bytes per observation.
    fn obs_len(&self) -> usize;
    /// `batch_size` rows drawn uniformly over rows, with replacement, using `rng`.
    fn sample(&mut self, batch_size: usize, rng: &mut Pcg64) -> Result<DemoBatch, LearnerError>;
}

/// Rows of (observation, action) held in memory.
#[derive(Debug, Clone, Default)]
pub struct DemoTable {
    obs_len: usize,
    obs: Vec<u8>,
    actions: Vec<u8>,
}

impl DemoTable {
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

impl DemoSource for DemoTable {
    fn num_rows(&self) -> usize {
        self.actions.len()
    }

    fn obs_len(&self) -> usize {
        self.obs_len
    }

    fn sample(&mut self, batch_size: usize, rng: &mut Pcg64) -> Result<DemoBatch, LearnerError> {
        let rows = self.actions.len();
        if rows == 0 {
            return Err(LearnerError::Demos("the demo table is empty".into()));
        }
        let mut batch = DemoBatch {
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

/// Mean negative log-likelihood of `actions` (`[B]` u32) under the policy at `obs`.
pub fn bc_loss(net: &Network, obs: &Tensor, actions: &Tensor) -> Result<Tensor, LearnerError> {
    let logp_all = log_softmax(&net.logits(obs)?, D::Minus1)?;
    let logp = logp_all.gather(&actions.unsqueeze(1)?, 1)?.squeeze(1)?;
    Ok(logp.mean_all()?.neg()?)
}
