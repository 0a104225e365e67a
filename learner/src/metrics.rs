//! Per-update metrics rows (`metrics.jsonl`) and the window of recent training episodes.

use std::collections::VecDeque;

use headstart_envs::EpisodeRecord;
use serde::{Deserialize, Serialize};

/// The last `capacity` finished training episodes. Starts empty (the paper's deque starts
/// with a fake 0, which biases early values: spec/method.md 6.13).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeWindow {
    capacity: usize,
    returns: VecDeque<f64>,
    successes: VecDeque<bool>,
    /// Every episode ever pushed.
    pub total: u64,
}

impl EpisodeWindow {
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            returns: VecDeque::new(),
            successes: VecDeque::new(),
            total: 0,
        }
    }

    pub fn push(&mut self, ep: &EpisodeRecord) {
        if self.returns.len() == self.capacity {
            self.returns.pop_front();
            self.successes.pop_front();
        }
        self.returns.push_back(ep.episode_return);
        self.successes.push_back(ep.success);
        self.total += 1;
    }

    /// Mean return, `None` before the first episode.
    pub fn mean_return(&self) -> Option<f64> {
        (!self.returns.is_empty())
            .then(|| self.returns.iter().sum::<f64>() / self.returns.len() as f64)
    }

    /// Fraction of successful episodes, `None` before the first episode.
    pub fn success_rate(&self) -> Option<f64> {
        (!self.successes.is_empty()).then(|| {
            self.successes.iter().filter(|&&s| s).count() as f64 / self.successes.len() as f64
        })
    }
}

/// One row of `metrics.jsonl`, written after every update. Undefined values (no episode
/// finished yet, no BC, constant returns) are `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Environment frames consumed so far.
    pub frames: u64,
    /// PPO updates done (= policy version).
    pub updates: u64,
    /// Mean return of the last 100 finished training episodes.
    pub return_mean100: Option<f64>,
    /// Success rate of the last 100 finished training episodes.
    pub success_rate100: Option<f64>,
    /// Frames of this update / wall time of this update (rollout + PPO + BC).
    pub fps: f64,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clipfrac: f64,
    pub explained_variance: Option<f64>,
    /// Mean loss of this update's concurrent BC steps.
    pub bc_loss: Option<f64>,
    /// Wall-clock seconds since the run started (including pre-training).
    pub wall_s: f64,
    /// Training episodes finished so far.
    pub episodes: u64,
}

/// `Some(x)` when finite, `None` for NaN/inf (JSON has no NaN).
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}
