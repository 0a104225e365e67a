//! What the learner service reports as it goes: one [`LearnerEvent`] per step of the run
//! (the CLI prints each as one JSON line; `headstart train`'s supervisor reads them back),
//! and [`UpdateRow`] (`crate::metrics`), the row of one update, which is also the line it
//! appends to `metrics.jsonl`.
//!
//! Rows and events go out through `serde_json::Value` (see [`to_line`]): its map sorts the
//! keys, so every line reads the same whichever way it was built.

use serde::{Deserialize, Serialize};

use crate::metrics::nullable;
pub use crate::metrics::{PhaseMs, UpdateRow};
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
            behaviour_kl: Some(0.0),
            clipfrac: 0.1,
            explained_variance: None,
            bc_loss: Some(1.2),
            bc_steps: 15,
            intrinsic_mean: None,
            return_mean100: None,
            levels_solved: 0,
            success_rate100: None,
            episodes_in_window: 12,
            episodes_total: 12,
            demo_rows: 900,
            actors_alive: 4,
            server_frames: 6144,
            fps: 4096.0,
            wall_s: 1.5,
            weights_sha256: "ab".into(),
            backend: crate::Backend::Fused,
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
