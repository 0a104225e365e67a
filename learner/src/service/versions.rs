//! The version protocol: which version this learner process serves, and publishing again
//! when the server lost it.
//!
//! A resumed learner's weights, and weights published again after a lost server, go out
//! under the version they were checkpointed with: a run with faults then numbers its
//! versions as a calm run does (`weights_sha256` covers the version in the header), and no
//! actor collects twice on one set of weights. Nobody waits for a version that never
//! comes: actors resend their last rollout on every new connection and the server keeps the
//! last batch it handed out (a learner that died holding it asks again). Only a server
//! serving a version above the checkpoint's (a checkpoint lost with an OS crash) makes the
//! learner go above it.

use std::time::Instant;

use headstart_proto::v1::StatsReply;

use super::checkpoints::Checkpoints;
use super::error::ServiceError;
use super::events::LearnerEvent;
use super::link::Link;
use super::publish::publish;
use super::{Events, emit};
use crate::Learner;
use crate::metrics::SolvedLevels;

/// The version this process serves: the checkpoint's (`resumed`) unless the server serves a
/// newer one; a fresh learner's is above whatever the server serves.
pub fn first_version(resumed: Option<u64>, stats: &StatsReply) -> u64 {
    let served = stats.weights_served.then_some(stats.weights_version);
    match (resumed, served) {
        (Some(saved), Some(served)) if served > saved => served + 1,
        (Some(saved), _) => saved,
        (None, Some(served)) => served + 1,
        (None, None) => 0,
    }
}

/// Progress that lives beside the learner: the version it serves and the training time.
pub struct Run {
    pub version: u64,
    pub wall_before: f64,
    pub started: Instant,
    pub checkpoints: Option<Checkpoints>,
    /// The training levels solved so far, from the rollout chunks trained on.
    pub solved: SolvedLevels,
}

impl Run {
    pub fn wall_s(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// The checkpoint after an update (fsynced when due).
    pub fn checkpoint(&self, learner: &Learner) -> Result<(), ServiceError> {
        self.save(learner, false)
    }

    /// The checkpoint a stop leaves behind, on disk.
    pub fn final_checkpoint(&self, learner: &Learner) -> Result<(), ServiceError> {
        self.save(learner, true)
    }

    fn save(&self, learner: &Learner, fsync: bool) -> Result<(), ServiceError> {
        match &self.checkpoints {
            Some(c) => c.save(learner, self.version, self.wall_s(), &self.solved, fsync),
            None => Ok(()),
        }
    }
}

/// Before waiting for rollouts of `run.version`: if the server does not serve it (it
/// restarted, or a publish was lost with it), checkpoint and publish the weights again as a
/// new version. None on shutdown.
pub async fn ensure_served(
    link: &mut Link,
    learner: &Learner,
    run: &mut Run,
    events: &Events,
) -> Result<Option<()>, ServiceError> {
    loop {
        let Some(stats) = link.stats().await? else {
            return Ok(None);
        };
        if stats.weights_served && stats.weights_version == run.version {
            return Ok(Some(()));
        }
        let lost = run.version;
        run.version = first_version(Some(run.version), &stats);
        tracing::warn!(
            lost,
            served = stats.weights_served.then_some(stats.weights_version),
            version = run.version,
            "the server does not serve this learner's version; publishing it again"
        );
        run.checkpoint(learner)?;
        let Some((version, weights_sha256)) = publish(link, learner, run.version).await? else {
            return Ok(None);
        };
        emit(
            events,
            LearnerEvent::Republished {
                version,
                lost,
                weights_sha256,
            },
        );
    }
}
