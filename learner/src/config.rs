//! Hyperparameters, with the paper's Table A values as presets (docs/METHOD.md 2.4).

use serde::{Deserialize, Serialize};

use crate::error::LearnerError;

/// PPO hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PpoConfig {
    /// Epochs over each rollout batch.
    pub epochs: usize,
    /// Minibatches per epoch (minibatch size = batch / minibatches).
    pub minibatches: usize,
    /// Adam learning rate (constant; also used by BC, which steps the same optimiser).
    pub lr: f64,
    /// Adam epsilon (PyTorch/CleanRL PPO 1e-5, not candle's 1e-8); no weight decay.
    pub adam_eps: f64,
    pub gamma: f64,
    pub gae_lambda: f64,
    /// Ratio clip and value clip range.
    pub clip: f64,
    pub ent_coef: f64,
    pub vf_coef: f64,
    /// Global grad-norm limit, applied per optimiser group.
    pub max_grad_norm: f64,
    /// Bootstrap from V(final obs) when an episode hits the time limit. The paper treats
    /// timeouts as terminal, so the default is `false`.
    pub bootstrap_on_timeout: bool,
}

impl PpoConfig {
    /// MiniGrid column of Table A: 4 epochs x 4 minibatches, lr 1e-4, gamma 0.99.
    pub fn minigrid() -> Self {
        Self {
            epochs: 4,
            minibatches: 4,
            lr: 1e-4,
            adam_eps: 1e-5,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            ent_coef: 0.01,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            bootstrap_on_timeout: false,
        }
    }

    /// Procgen column of Table A: 3 epochs x 8 minibatches, lr 5e-4, gamma 0.999.
    pub fn procgen() -> Self {
        Self {
            epochs: 3,
            minibatches: 8,
            lr: 5e-4,
            gamma: 0.999,
            ..Self::minigrid()
        }
    }

    pub fn validate(&self) -> Result<(), LearnerError> {
        if self.epochs == 0 {
            return Err(LearnerError::config("epochs", "must be at least 1"));
        }
        if self.minibatches == 0 {
            return Err(LearnerError::config("minibatches", "must be at least 1"));
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(LearnerError::config(
                "lr",
                format!("must be positive and finite, got {}", self.lr),
            ));
        }
        for (name, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(LearnerError::config(
                    name,
                    format!("must be in [0, 1], got {v}"),
                ));
            }
        }
        if [self.clip, self.max_grad_norm, self.adam_eps]
            .iter()
            .any(|&v| v.is_nan() || v <= 0.0)
        {
            return Err(LearnerError::config(
                "clip/max_grad_norm/adam_eps",
                "must be positive",
            ));
        }
        Ok(())
    }
}

/// Behaviour-cloning schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BcConfig {
    /// Rows per BC step, sampled uniformly with replacement (paper 256).
    pub batch_size: usize,
    /// BC steps before online RL starts (paper 3,000 or 10,000; 0 = none).
    pub pretrain_steps: usize,
    /// BC steps after every PPO update (paper 5; 0 = PPO only).
    pub bc_batches: usize,
}

impl Default for BcConfig {
    fn default() -> Self {
        Self {
            batch_size: 256,
            pretrain_steps: 0,
            bc_batches: 5,
        }
    }
}

impl BcConfig {
    pub fn validate(&self) -> Result<(), LearnerError> {
        if self.batch_size == 0 {
            return Err(LearnerError::config("bc_batch_size", "must be at least 1"));
        }
        Ok(())
    }
}

/// Which code computes the PPO and BC steps (forward, loss gradients, backward, gradient
/// clipping, Adam): the run config's `learner.backend`, recorded (as resolved) in every
/// metrics row and checkpoint. Both compute the same updates up to float rounding; the
/// tests hold the fused path against candle's graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// `fused` where it applies (the CPU), `candle` elsewhere.
    #[default]
    Auto,
    /// candle's tensor graph and autograd: every network, every device.
    Candle,
    /// `learner::fused`: the steps written out on host buffers (CPU only): the MiniGrid
    /// MLPs', and the IMPALA network's through `headstart_policy::host_impala`.
    Fused,
}

impl Backend {
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Auto => "auto",
            Backend::Candle => "candle",
            Backend::Fused => "fused",
        }
    }

    pub fn is_auto(&self) -> bool {
        *self == Backend::Auto
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Backend {
    type Err = LearnerError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "auto" => Ok(Backend::Auto),
            "candle" => Ok(Backend::Candle),
            "fused" => Ok(Backend::Fused),
            other => Err(LearnerError::Config {
                name: "backend",
                reason: format!("{other:?}: expected auto, candle or fused"),
            }),
        }
    }
}
