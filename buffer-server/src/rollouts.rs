//! The rollouts table: on-policy chunks tagged with the policy version that produced them.
//!
//! - sync: the learner asking for version v gets exactly `steps` steps of version v (whole
//!   chunks, ordered by (actor, first env slot, sequence) so the batch is deterministic);
//!   older chunks are dropped as stale.
//! - async: the freshest chunks with `version >= v - max_policy_lag`; older ones are
//!   dropped and counted.
//!
//! Either way a request gives up after its timeout (a dead actor never deadlocks the
//! learner) and returns what is there, marked `timed_out`.

use std::sync::Mutex;
use std::time::Duration;

use headstart_proto::v1::{RolloutBatch, RolloutChunk};
use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;

use crate::config::{RolloutsConfig, SyncMode};

#[derive(Debug, Default)]
struct Inner {
    chunks: Vec<RolloutChunk>,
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

    /// Queues a validated chunk; beyond `max_queued_chunks` the oldest is dropped.
    pub fn push(&self, chunk: RolloutChunk) {
        let mut inner = self.inner.lock().expect("rollouts lock");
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
        if available < steps && !force {
            return None;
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
        Some(RolloutBatch {
            chunks,
            dropped_stale,
            timed_out: available < steps,
        })
    }

    /// The batch for `version`; waits at most `timeout` (or until `shutdown`).
    pub async fn next(
        &self,
        version: u64,
        steps: usize,
        timeout: Duration,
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
        self.try_take(version, steps, true)
            .expect("a forced take always returns a batch")
    }
}
