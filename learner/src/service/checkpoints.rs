//! The learner role's state in its run dir: `checkpoints/latest.safetensors` (the learner
//! crate's checkpoint plus the published version and the training time), kept consistent
//! over restarts with the rows of `metrics.jsonl` (`crate::metrics::MetricsLog`).

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use candle_core::Device;

use super::error::ServiceError;
use crate::checkpoint::{read_checkpoint, write_replacing};
use crate::metrics::SolvedLevels;
use crate::{Learner, LearnerConfig, LearnerError};

/// How old the last fsynced checkpoint may get.
const CHECKPOINT_FSYNC_EVERY: Duration = Duration::from_secs(10);

/// Where the learner's state goes: `<run-dir>/checkpoints/latest.safetensors`.
///
/// A checkpoint is written after every update (before its version is published), and
/// fsynced when the last fsynced one is [`CHECKPOINT_FSYNC_EVERY`] old, and at the end: an
/// fsync per update cost 1-3 ms of the learner's ~35 ms O1Dlhb update, on its critical
/// path. Every checkpoint survives a crash of the learner process (the kernel holds what
/// was written); an OS crash or power loss rolls back at most that long.
pub struct Checkpoints {
    pub path: PathBuf,
    last_fsync: Cell<Option<Instant>>,
}

/// What the service learner keeps beside the learner crate's state in a checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct Saved {
    role: String,
    /// The version published with these weights.
    pub version: u64,
    /// Seconds of training before this checkpoint, over all of the run's learner processes.
    pub wall_s: f64,
    /// The training levels solved so far (absent in older checkpoints).
    #[serde(default)]
    pub solved: SolvedLevels,
}

impl Checkpoints {
    /// `<run_dir>/checkpoints/latest.safetensors`, its folder created.
    pub fn in_run_dir(run_dir: &Path) -> Result<Self, ServiceError> {
        let folder = run_dir.join("checkpoints");
        std::fs::create_dir_all(&folder)
            .map_err(ServiceError::io(format!("creating {}", folder.display())))?;
        Ok(Self {
            path: folder.join("latest.safetensors"),
            last_fsync: Cell::new(None),
        })
    }

    /// Writes the checkpoint; `fsync` forces it to disk now (else it is when due).
    pub fn save(
        &self,
        learner: &Learner,
        version: u64,
        wall_s: f64,
        solved: &SolvedLevels,
        fsync: bool,
    ) -> Result<(), ServiceError> {
        let saved = Saved {
            role: "learner".into(),
            version,
            wall_s,
            solved: solved.clone(),
        };
        let extra = serde_json::to_value(saved).expect("Saved is plain data");
        let bytes = learner.checkpoint_bytes(&extra)?;
        let fsync = fsync
            || self
                .last_fsync
                .get()
                .is_none_or(|at| at.elapsed() >= CHECKPOINT_FSYNC_EVERY);
        write_replacing(&self.path, &bytes, fsync)?;
        if fsync {
            self.last_fsync.set(Some(Instant::now()));
        }
        Ok(())
    }

    /// The checkpoint's learner and what was saved with it; a checkpoint of other arguments
    /// or another role cannot be resumed.
    pub fn load(&self, config: &LearnerConfig) -> Result<(Learner, Saved), ServiceError> {
        let place = self.path.display();
        let (learner, extra) = read_checkpoint(&self.path, &Device::Cpu).map_err(|e| match e {
            LearnerError::Checkpoint { .. } | LearnerError::Config { .. } => {
                ServiceError::Resume(e.to_string())
            }
            other => other.into(),
        })?;
        let saved: Saved = serde_json::from_value(extra)
            .ok()
            .filter(|s: &Saved| s.role == "learner")
            .ok_or_else(|| {
                ServiceError::Resume(format!("checkpoint {place} is not a learner role's"))
            })?;
        if learner.config() != config {
            return Err(ServiceError::Resume(format!(
                "checkpoint {place} was written with other arguments (saved {:?}, given {config:?})",
                learner.config()
            )));
        }
        Ok((learner, saved))
    }
}
