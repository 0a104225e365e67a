//! What the learner service reports as it goes: one [`LearnerEvent`] per step of the run
//! (the CLI prints each as one JSON line; `headstart train`'s supervisor reads them back),
//! and [`UpdateRow`], the row of one update, which is also the line it appends to
//! `metrics.jsonl`.
//!
//! Rows and events go out through `serde_json::Value` (see [`to_line`]): its map sorts the
//! keys, so every line reads the same whichever way it was built.

use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{Map, Value};

/// Progress as it happens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum LearnerEvent {
    Connected {
        server: String,
    },
    /// Resumed from the run dir's checkpoint; `version` is the first this process serves.
    Resumed {
        version: u64,
        checkpoint_version: u64,
        update: u64,
        frames: u64,
        bc_steps: u64,
    },
    Pretrained {
        steps: usize,
        #[serde(deserialize_with = "nullable")]
        bc_loss: f64,
    },
    /// The BC-only evaluation after pre-training (its row as the evaluator built it; it is
    /// written to `metrics.jsonl` too).
    PretrainEval(Map<String, Value>),
    /// The first version of this process.
    Published {
        version: u64,
        weights_sha256: String,
    },
    /// The server did not serve this learner's version (it restarted, or a publish was lost
    /// with it): the weights went out again as `version`.
    Republished {
        version: u64,
        lost: u64,
        weights_sha256: String,
    },
    /// Boxed: a row is ten times the size of every other event.
    Update(Box<UpdateRow>),
    /// A collection's export (`headstart collect`) of the demos table as a dataset.
    Collected(Collected),
    Stopped {
        updates: u64,
        frames: u64,
        bc_steps: u64,
        version: u64,
    },
}

/// One update of the learner role: its `metrics.jsonl` row (with `"event": "update"`).
/// Undefined values are `null`: no BC, no BeBold, constant returns, a window not yet full.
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
    pub episodes_in_window: u64,
    pub episodes_total: u64,
    /// The demos table's rows as the server's Stats reported them.
    pub demo_rows: u64,
    pub actors_alive: u32,
    /// Frames the actors reported to the server.
    pub server_frames: u64,
    /// Seconds of training over all of the run's learner processes.
    #[serde(deserialize_with = "nullable")]
    pub wall_s: f64,
    /// sha256 of the published safetensors bytes.
    pub weights_sha256: String,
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

/// One dataset a collection exported.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Collected {
    pub threshold: f64,
    pub file: String,
    pub episodes: u64,
    pub rows: u64,
    pub update: u64,
    pub frames: u64,
    pub return_mean100: Option<f64>,
    /// Thresholds still to export.
    pub remaining: usize,
}

/// A number that JSON wrote as `null` (serde_json writes NaN and infinities so) reads back
/// as NaN, so a row with a diverged loss still parses.
fn nullable<'de, D: Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(deserializer)?.unwrap_or(f64::NAN))
}

/// `value` as one JSON line, keys sorted.
pub fn to_line(value: &impl Serialize) -> String {
    serde_json::to_value(value)
        .unwrap_or(Value::Null)
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> UpdateRow {
        UpdateRow {
            update: 3,
            policy_version: 2,
            published: 3,
            frames: 6144,
            chunks: 4,
            steps: 2048,
            timed_out: false,
            dropped_stale: 0,
            policy_lag_min: Some(0),
            policy_lag_avg: 0.0,
            policy_lag_max: Some(0),
            policy_loss: f64::NAN,
            value_loss: 0.5,
            entropy: 1.9,
            approx_kl: 0.01,
            clipfrac: 0.1,
            explained_variance: None,
            bc_loss: Some(1.2),
            bc_steps: 15,
            intrinsic_mean: None,
            return_mean100: None,
            episodes_in_window: 12,
            episodes_total: 12,
            demo_rows: 900,
            actors_alive: 4,
            server_frames: 6144,
            wall_s: 1.5,
            weights_sha256: "ab".into(),
            phase_ms: PhaseMs {
                rollout_wait: 1.0,
                ppo: 2.0,
                bc: 3.0,
            },
            test_return: None,
            test_success: None,
            test_policy_version: Some(2),
        }
    }

    #[test]
    fn an_update_line_reads_back_as_the_same_row() {
        let line = to_line(&LearnerEvent::Update(Box::new(row())));
        let value: Value = serde_json::from_str(&line).unwrap();
        assert_eq!(value["event"], "update");
        assert_eq!(value["policy_loss"], Value::Null, "NaN is written as null");
        assert!(
            value.get("test_return").is_none(),
            "absent without an evaluation"
        );
        let LearnerEvent::Update(back) = serde_json::from_str(&line).unwrap() else {
            panic!("not an update: {line}");
        };
        assert!(back.policy_loss.is_nan());
        assert_eq!(back.weights_sha256, "ab");
        assert_eq!(back.test_policy_version, Some(2));
        assert_eq!(to_line(&LearnerEvent::Update(back)), line);
    }

    #[test]
    fn a_pretrain_eval_row_keeps_its_keys() {
        let mut map = Map::new();
        map.insert("update".into(), 0.into());
        map.insert("pretrain_eval_return".into(), 0.25.into());
        let line = to_line(&LearnerEvent::PretrainEval(map.clone()));
        assert_eq!(
            line,
            r#"{"event":"pretrain_eval","pretrain_eval_return":0.25,"update":0}"#
        );
        let back: LearnerEvent = serde_json::from_str(&line).unwrap();
        assert_eq!(back, LearnerEvent::PretrainEval(map));
    }
}
