//! The rollouts table: on-policy chunks tagged with the policy version that produced them.
//!
//! - sync: the learner asking for version v gets exactly `steps` steps of version v (whole
//!   chunks, ordered by (actor, first env slot, sequence) so the batch is deterministic);
//!   older chunks are dropped as stale.
//! - async: the freshest chunks with `version >= v - max_policy_lag`; older ones are
//!   dropped and counted.
//!
//! Either way a request gives up after its timeout (a dead actor never deadlocks the
//! learner) and returns what is there, marked `timed_out`; or, with `require_full` (sync),
//! takes nothing and returns an empty batch marked `timed_out`, so the learner asks again.
//!
//! Sync mode, where a run must repeat over restarts of its roles: the last whole batch
//! handed out is kept, so a learner restarted from its checkpoint that asks for the same
//! version again, and finds no new chunks of it, gets the same chunks; a chunk sent again
//! (an actor resends its last rollout after a reconnect or a restart) is dropped when one
//! of the same (actor, slot, sequence, version) is queued or was handed out, or its version
//! is older than the one handed out.

use std::sync::Mutex;
use std::time::Duration;

use headstart_proto::v1::{RolloutBatch, RolloutChunk};
use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;

use crate::config::{RolloutsConfig, SyncMode};

#[derive(Debug, Default)]
struct Inner {
    chunks: Vec<RolloutChunk>,
    /// Sync mode: the last whole batch handed out, and its version.
    handed: Option<(u64, RolloutBatch)>,
    /// Chunks dropped as resends of one already queued or handed out.
    duplicates_total: u64,
    /// Dropped since the last batch was handed out.
    dropped_since: u64,
    dropped_total: u64,
}

#[derive(Debug)]
pub struct RolloutQueue {
    config: RolloutsConfig,
    inner: Mutex<Inner>,
    arrived: Notify,
}

fn chunk_steps(chunk: &RolloutChunk) -> usize {
    chunk.num_steps as usize * chunk.env_slots.len()
}

impl Inner {
    /// Sync mode: `chunk` was queued already, or its version's batch went out already.
    fn is_resend(&self, chunk: &RolloutChunk) -> bool {
        let same = |other: &RolloutChunk| {
            other.policy_version == chunk.policy_version && order_key(other) == order_key(chunk)
        };
        let handed = self.handed.as_ref().is_some_and(|(version, batch)| {
            chunk.policy_version < *version || batch.chunks.iter().any(same)
        });
        handed || self.chunks.iter().any(same)
    }
}

fn order_key(chunk: &RolloutChunk) -> (u32, u32, u64) {
    (
        chunk.actor_id,
        chunk.env_slots.first().copied().unwrap_or(0),
        chunk.sequence,
    )
}

impl RolloutQueue {
    pub fn new(config: RolloutsConfig) -> Self {
        Self {
            config,
            inner: Mutex::new(Inner::default()),
            arrived: Notify::new(),
        }
    }

    pub fn config(&self) -> &RolloutsConfig {
        &self.config
    }

    /// Queues a validated chunk; beyond `max_queued_chunks` the oldest is dropped. Sync
    /// mode: a resend of a queued chunk, or of a version already handed out, is dropped;
    /// false then.
    pub fn push(&self, chunk: RolloutChunk) -> bool {
        let mut inner = self.inner.lock().expect("rollouts lock");
        if self.config.mode == SyncMode::Sync && inner.is_resend(&chunk) {
            inner.duplicates_total += 1;
            metrics::counter!("headstart_rollout_chunks_resent_total").increment(1);
            return false;
        }
        if inner.chunks.len() >= self.config.max_queued_chunks.max(1) {
            inner.chunks.remove(0);
            inner.dropped_since += 1;
            inner.dropped_total += 1;
            metrics::counter!("headstart_rollout_chunks_dropped_total").increment(1);
        }
        inner.chunks.push(chunk);
        metrics::gauge!("headstart_rollout_chunks_queued").set(inner.chunks.len() as f64);
        drop(inner);
        self.arrived.notify_waiters();
        true
    }

    /// (queued, dropped in total).
    pub fn counts(&self) -> (u64, u64) {
        let inner = self.inner.lock().expect("rollouts lock");
        (inner.chunks.len() as u64, inner.dropped_total)
    }

    fn is_stale(&self, chunk: &RolloutChunk, version: u64) -> bool {
        match self.config.mode {
            SyncMode::Sync => chunk.policy_version < version,
            SyncMode::Async => {
                chunk.policy_version < version.saturating_sub(self.config.max_policy_lag)
            }
        }
    }

    fn is_candidate(&self, chunk: &RolloutChunk, version: u64) -> bool {
        match self.config.mode {
            SyncMode::Sync => chunk.policy_version == version,
            SyncMode::Async => true,
        }
    }

    /// Drops stale chunks; takes a batch when enough steps are there (or `force`).
    fn try_take(&self, version: u64, steps: usize, force: bool) -> Option<RolloutBatch> {
        let mut inner = self.inner.lock().expect("rollouts lock");
        let before = inner.chunks.len();
        inner.chunks.retain(|c| !self.is_stale(c, version));
        let dropped = (before - inner.chunks.len()) as u64;
        inner.dropped_since += dropped;
        inner.dropped_total += dropped;
        metrics::counter!("headstart_rollout_chunks_dropped_total").increment(dropped);
        let mut candidates: Vec<usize> = (0..inner.chunks.len())
            .filter(|&i| self.is_candidate(&inner.chunks[i], version))
            .collect();
        let available: usize = candidates
            .iter()
            .map(|&i| chunk_steps(&inner.chunks[i]))
            .sum();
        if available < steps {
            if let Some((handed, batch)) = &inner.handed
                && *handed == version
            {
                // The same version asked again with nothing new for it: a learner
                // restarted from its checkpoint, which gets the batch its last life took.
                return Some(batch.clone());
            }
            if !force {
                return None;
            }
        }
        // Freshest first (async), then the deterministic (actor, slot, sequence) order.
        candidates.sort_by_key(|&i| {
            let c = &inner.chunks[i];
            (std::cmp::Reverse(c.policy_version), order_key(c))
        });
        let mut taken = Vec::new();
        let mut total = 0;
        for i in candidates {
            let n = chunk_steps(&inner.chunks[i]);
            if total + n <= steps {
                total += n;
                taken.push(i);
            }
        }
        taken.sort_unstable_by(|a, b| b.cmp(a));
        let mut chunks: Vec<RolloutChunk> =
            taken.into_iter().map(|i| inner.chunks.remove(i)).collect();
        chunks.sort_by_key(order_key);
        let dropped_stale = std::mem::take(&mut inner.dropped_since);
        metrics::gauge!("headstart_rollout_chunks_queued").set(inner.chunks.len() as f64);
        if let Some(lag) = chunks
            .iter()
            .map(|c| version.saturating_sub(c.policy_version))
            .max()
        {
            metrics::gauge!("headstart_policy_lag_max").set(lag as f64);
        }
        let batch = RolloutBatch {
            chunks,
            dropped_stale,
            timed_out: available < steps,
        };
        if self.config.mode == SyncMode::Sync && !batch.timed_out {
            inner.handed = Some((version, batch.clone()));
        }
        Some(batch)
    }

    /// The batch for `version`; waits at most `timeout` (or until `shutdown`). Then takes
    /// what is there, or (`require_full`, sync mode) nothing: an empty batch, `timed_out`.
    pub async fn next(
        &self,
        version: u64,
        steps: usize,
        timeout: Duration,
        require_full: bool,
        shutdown: &CancellationToken,
    ) -> RolloutBatch {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let arrived = self.arrived.notified();
            tokio::pin!(arrived);
            arrived.as_mut().enable();
            if let Some(batch) = self.try_take(version, steps, false) {
                return batch;
            }
            tokio::select! {
                _ = &mut arrived => {}
                _ = tokio::time::sleep_until(deadline) => break,
                _ = shutdown.cancelled() => break,
            }
        }
        if require_full && self.config.mode == SyncMode::Sync {
            return RolloutBatch {
                chunks: Vec::new(),
                dropped_stale: 0,
                timed_out: true,
            };
        }
        self.try_take(version, steps, true)
            .expect("a forced take always returns a batch")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(actor_id: u32, version: u64, sequence: u64) -> RolloutChunk {
        RolloutChunk {
            policy_version: version,
            actor_id,
            env_slots: vec![actor_id * 2, actor_id * 2 + 1],
            num_steps: 4,
            sequence,
            ..Default::default()
        }
    }

    fn layout(batch: &RolloutBatch) -> Vec<(u32, u64, u64)> {
        batch
            .chunks
            .iter()
            .map(|c| (c.actor_id, c.policy_version, c.sequence))
            .collect()
    }

    #[tokio::test]
    async fn resends_are_dropped_and_a_handed_batch_is_handed_again() {
        let queue = RolloutQueue::new(RolloutsConfig::default());
        let never = CancellationToken::new();
        let wait = Duration::from_millis(20);
        assert!(queue.push(chunk(0, 3, 7)));
        assert!(!queue.push(chunk(0, 3, 7)), "a resend of a queued chunk");
        // Half the steps: `require_full` takes nothing, and the chunk stays.
        let empty = queue.next(3, 16, wait, true, &never).await;
        assert!(empty.timed_out && empty.chunks.is_empty());
        assert!(queue.push(chunk(1, 3, 7)));
        let batch = queue.next(3, 16, wait, true, &never).await;
        assert!(!batch.timed_out);
        assert_eq!(layout(&batch), [(0, 3, 7), (1, 3, 7)]);
        // Asked again (a restarted learner): the same batch; its chunks resent: dropped.
        assert!(!queue.push(chunk(1, 3, 7)));
        assert_eq!(queue.next(3, 16, wait, true, &never).await, batch);
        assert_eq!(queue.counts().0, 0);
        // The next version goes on as before.
        assert!(queue.push(chunk(0, 4, 8)));
        assert!(queue.push(chunk(1, 4, 8)));
        let next = queue.next(4, 16, wait, true, &never).await;
        assert_eq!(layout(&next), [(0, 4, 8), (1, 4, 8)]);
    }
}
