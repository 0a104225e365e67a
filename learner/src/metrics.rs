//! Per-update metrics rows (`metrics.jsonl`) and the window of recent training episodes.

use headstart_envs::EpisodeRecord;
use headstart_proto::window::ReturnWindow;
use serde::{Deserialize, Serialize};

/// Adds a finished training episode to the window of the last 100 (`return_mean100`, `None`
/// until the window is full): the same window the buffer server reports in its Stats.
pub fn push_episode(window: &mut ReturnWindow, episode: &EpisodeRecord) {
    window.push(episode.episode_return, episode.success);
}

/// One row of `metrics.jsonl`, written after every update. Undefined values (no episode
/// finished yet, no BC, constant returns) are `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Environment frames consumed so far.
    pub frames: u64,
    /// PPO updates done (= policy version).
    pub updates: u64,
    /// Mean return of the last 100 finished training episodes; `None` until 100 have
    /// finished (a partial window holds the short, lucky episodes).
    pub return_mean100: Option<f64>,
    /// Success rate over the same full window.
    pub success_rate100: Option<f64>,
    /// Finished training episodes in that window (at most 100).
    pub episodes_in_window: u64,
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
    pub episodes_total: u64,
}

/// `Some(x)` when finite, `None` for NaN/inf (JSON has no NaN).
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}
