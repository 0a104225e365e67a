//! Per-update metrics rows (`metrics.jsonl`, one schema for the learner role and the serial
//! mode) and the window of recent training episodes.

use headstart_envs::EpisodeRecord;
use headstart_proto::window::ReturnWindow;
use serde::{Deserialize, Deserializer, Serialize};

use crate::config::Backend;
use crate::error::LearnerError;
use crate::service::LearnerEvent;

/// Adds a finished training episode to the window of the last 100 (`return_mean100`, `None`
/// until the window is full): the same window the buffer server reports in its Stats.
pub fn push_episode(window: &mut ReturnWindow, episode: &EpisodeRecord) {
    window.push(episode.episode_return, episode.success);
}

/// The training levels solved at least once so far (`levels_solved`): the paper's count of
/// levels "with a non-zero return" in 25M frames (Procgen: 150 of Ninja's 200 with PPO, 192
/// with Buffer_1ep). A level counts once a training step on it earned a positive reward:
/// every reward of MiniGrid, Ninja and Climber is non-negative, so that is an episode with a
/// positive return, and it reads the same from an actor's rollout chunks (the learner role)
/// as from finished episodes (`train --serial`). Kept in checkpoints: a resumed run goes on
/// counting.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SolvedLevels {
    levels: std::collections::BTreeSet<u64>,
}

impl SolvedLevels {
    /// Steps as a rollout chunk carries them: the level each step was on, its reward.
    pub fn observe_steps(&mut self, level_seeds: &[u64], rewards: &[f32]) {
        for (&level, &reward) in level_seeds.iter().zip(rewards) {
            if reward > 0.0 {
                self.levels.insert(level);
            }
        }
    }

    /// A finished episode.
    pub fn observe_episode(&mut self, episode: &EpisodeRecord) {
        if episode.episode_return > 0.0 {
            self.levels.insert(episode.level_seed);
        }
    }

    pub fn len(&self) -> u64 {
        self.levels.len() as u64
    }

    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }
}

/// One update: its `metrics.jsonl` row, the same in both modes (the learner role's, also
/// sent as its `"event": "update"` line, and `train --serial`'s, where one process plays the
/// server, the only actor and the learner). Undefined values are `null`: no BC, no BeBold,
/// constant returns, a window not yet full.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateRow {
    /// PPO updates done.
    pub update: u64,
    /// The version whose rollouts this update trained on.
    pub policy_version: u64,
    /// The version published after it.
    pub published: u64,
    /// Frames trained on so far.
    pub frames: u64,
    /// Rollout chunks in the batch, and their env steps.
    pub chunks: usize,
    pub steps: u64,
    /// The batch's NextRollout timed out before every actor's rollout arrived.
    pub timed_out: bool,
    pub dropped_stale: u64,
    /// Versions between the one trained on and the ones the chunks were collected with.
    pub policy_lag_min: Option<u64>,
    #[serde(deserialize_with = "nullable")]
    pub policy_lag_avg: f64,
    pub policy_lag_max: Option<u64>,
    #[serde(deserialize_with = "nullable")]
    pub policy_loss: f64,
    #[serde(deserialize_with = "nullable")]
    pub value_loss: f64,
    #[serde(deserialize_with = "nullable")]
    pub entropy: f64,
    #[serde(deserialize_with = "nullable")]
    pub approx_kl: f64,
    /// [`crate::PpoStats::behaviour_kl`]; absent in rows written before the column existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub behaviour_kl: Option<f64>,
    #[serde(deserialize_with = "nullable")]
    pub clipfrac: f64,
    pub explained_variance: Option<f64>,
    /// Mean loss of this update's BC steps.
    pub bc_loss: Option<f64>,
    pub bc_steps: u64,
    /// Mean BeBold intrinsic reward of the batch.
    pub intrinsic_mean: Option<f64>,
    /// A full window's mean, null until 100 training episodes have finished.
    pub return_mean100: Option<f64>,
    /// Distinct training levels solved at least once so far ([`SolvedLevels`]); 0 in rows
    /// written before the column existed.
    #[serde(default)]
    pub levels_solved: u64,
    /// Success rate over the same full window (serial mode; the server's Stats carry none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success_rate100: Option<f64>,
    pub episodes_in_window: u64,
    pub episodes_total: u64,
    /// The demos table's rows as the server's Stats reported them.
    pub demo_rows: u64,
    pub actors_alive: u32,
    /// Frames the actors reported to the server.
    pub server_frames: u64,
    /// Frames of this update over its wall time (rollout wait or rollout, PPO, BC).
    #[serde(deserialize_with = "nullable")]
    pub fps: f64,
    /// Seconds of training over all of the run's learner processes.
    #[serde(deserialize_with = "nullable")]
    pub wall_s: f64,
    /// sha256 of the published safetensors bytes.
    pub weights_sha256: String,
    /// The learner's backend (`learner.backend` resolved: fused or candle).
    #[serde(default)]
    pub backend: Backend,
    pub phase_ms: PhaseMs,
    /// The evaluator's latest evaluation, when one has reported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_return: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_success: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_policy_version: Option<u64>,
}

/// Where an update's wall time went, in milliseconds: waiting for this version's rollouts
/// (actors stepping, transport), the PPO epochs (the BC rows' SampleDemos and the Stats
/// call run meanwhile), the BC steps; checkpoint and publish follow.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhaseMs {
    #[serde(deserialize_with = "nullable")]
    pub rollout_wait: f64,
    #[serde(deserialize_with = "nullable")]
    pub ppo: f64,
    #[serde(deserialize_with = "nullable")]
    pub bc: f64,
}

/// `Some(x)` when finite, `None` for NaN/inf (JSON has no NaN).
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// A number that JSON wrote as `null` (serde_json writes NaN and infinities so) reads back
/// as NaN, so a row with a diverged loss still parses.
pub(crate) fn nullable<'de, D: Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(deserializer)?.unwrap_or(f64::NAN))
}

/// A run folder's metrics, the same in both modes: `metrics.jsonl` (one JSON line per
/// [`LearnerEvent`] that is a row: each update, the BC-only evaluation) and, beside it, a
/// TensorBoard event file of the same rows' scalars ([`crate::tensorboard`]).
pub struct MetricsLog {
    jsonl: std::fs::File,
    events: crate::tensorboard::EventWriter,
}

impl MetricsLog {
    /// Opens `dir/metrics.jsonl`: appended to after the rows past `resumed_updates` are
    /// dropped (a resume), or created empty; and a new event file.
    pub fn open(dir: &std::path::Path, resumed_updates: Option<u64>) -> Result<Self, LearnerError> {
        let path = dir.join("metrics.jsonl");
        let io = |path: &std::path::Path| {
            let path = path.display().to_string();
            move |source| LearnerError::Io { path, source }
        };
        let jsonl = match resumed_updates {
            Some(updates) => {
                crate::checkpoint::truncate_metrics(&path, "update", updates)?;
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&path)
            }
            None => std::fs::File::create(&path),
        }
        .map_err(io(&path))?;
        let events = crate::tensorboard::EventWriter::create(dir).map_err(io(dir))?;
        Ok(Self { jsonl, events })
    }

    /// Appends `event` as one line (flushed: a crash keeps it) and its scalars.
    pub fn append(&mut self, event: &LearnerEvent) -> Result<(), LearnerError> {
        use std::io::Write;
        let path = "metrics.jsonl".to_owned();
        writeln!(self.jsonl, "{}", crate::service::to_line(event))
            .and_then(|()| self.jsonl.flush())
            .map_err(|source| LearnerError::Io { path, source })?;
        self.events
            .write_event(event)
            .map_err(|source| LearnerError::Io {
                path: self.events.path().display().to_string(),
                source,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(level_seed: u64, episode_return: f64) -> EpisodeRecord {
        EpisodeRecord {
            env_index: 0,
            level_seed,
            episode_return,
            length: 10,
            success: episode_return > 0.0,
            truncated: false,
        }
    }

    /// A level counts once, only for a positive reward, and the two ways in (rollout steps,
    /// finished episodes) agree on the same play.
    #[test]
    fn solved_levels_count_each_rewarded_level_once() {
        let mut from_steps = SolvedLevels::default();
        from_steps.observe_steps(
            &[4, 4, 4, 7, 7, 9, 9],
            &[0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 10.0],
        );
        from_steps.observe_steps(&[4, 5], &[10.0, 0.0]);
        assert_eq!(from_steps.len(), 2);
        let mut from_episodes = SolvedLevels::default();
        for (level, ret) in [(4, 10.0), (7, 0.0), (9, 10.0), (4, 10.0), (5, 0.0)] {
            from_episodes.observe_episode(&episode(level, ret));
        }
        assert_eq!(from_episodes, from_steps);
        assert!(SolvedLevels::default().is_empty());
    }
}
