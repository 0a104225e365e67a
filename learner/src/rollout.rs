//! On-policy rollout batches: the layout PPO consumes. Collecting one is the actor's
//! (`headstart_actor::collect_rollout`; the serial mode steps its envs the same way).

use crate::error::LearnerError;

/// `num_steps` steps of `num_envs` envs, step-major (index `t * num_envs + e`).
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    pub num_steps: usize,
    pub num_envs: usize,
    /// Bytes per observation.
    pub obs_len: usize,
    /// Observations the actions were taken at, `[T * N * obs_len]`.
    pub obs: Vec<u8>,
    pub actions: Vec<u8>,
    /// log pi_old(a|s) of the behaviour policy.
    pub log_probs: Vec<f32>,
    /// V_old(s) of the behaviour policy.
    pub values: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// V(final observation) at truncated steps (0 elsewhere, and when not bootstrapping).
    pub truncation_values: Vec<f32>,
    /// V(s_T) after the last step, per env.
    pub last_values: Vec<f32>,
}

impl Rollout {
    /// An empty rollout of `num_steps` x `num_envs` steps, every column's capacity reserved.
    pub fn with_capacity(num_steps: usize, num_envs: usize, obs_len: usize) -> Self {
        let total = num_steps * num_envs;
        Self {
            num_steps,
            num_envs,
            obs_len,
            obs: Vec::with_capacity(total * obs_len),
            actions: Vec::with_capacity(total),
            log_probs: Vec::with_capacity(total),
            values: Vec::with_capacity(total),
            rewards: Vec::with_capacity(total),
            terminated: Vec::with_capacity(total),
            truncated: Vec::with_capacity(total),
            truncation_values: Vec::with_capacity(total),
            last_values: Vec::with_capacity(num_envs),
        }
    }

    pub fn len(&self) -> usize {
        self.num_steps * self.num_envs
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every column has the length the header says, actions are in range.
    pub fn validate(&self, num_actions: usize) -> Result<(), LearnerError> {
        let n = self.len();
        if n == 0 {
            return Err(LearnerError::Rollout("empty batch".into()));
        }
        let cols: [(&str, usize); 8] = [
            ("actions", self.actions.len()),
            ("log_probs", self.log_probs.len()),
            ("values", self.values.len()),
            ("rewards", self.rewards.len()),
            ("terminated", self.terminated.len()),
            ("truncated", self.truncated.len()),
            ("truncation_values", self.truncation_values.len()),
            ("obs rows", self.obs.len() / self.obs_len.max(1)),
        ];
        for (name, len) in cols {
            if len != n {
                return Err(LearnerError::Rollout(format!(
                    "`{name}` has {len} entries, expected {n}"
                )));
            }
        }
        if self.obs.len() != n * self.obs_len {
            return Err(LearnerError::Rollout(format!(
                "`obs` has {} bytes, expected {}",
                self.obs.len(),
                n * self.obs_len
            )));
        }
        if self.last_values.len() != self.num_envs {
            return Err(LearnerError::Rollout(format!(
                "`last_values` has {} entries, expected {}",
                self.last_values.len(),
                self.num_envs
            )));
        }
        if let Some(i) = self.actions.iter().position(|&a| a as usize >= num_actions) {
            return Err(LearnerError::Rollout(format!(
                "action {} at row {i} is out of range 0..{num_actions}",
                self.actions[i]
            )));
        }
        Ok(())
    }
}
