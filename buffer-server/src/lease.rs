//! Actor ids leased to holders that have no ordinal of their own (a Kubernetes Deployment's
//! pods; issue 17). The lowest free id goes out, so ids stay dense from 0: a sync-mode
//! learner waits for the chunks of ids 0 .. actors.count - 1.
//!
//! An id is held while it is live: its lease was asked for, or its actor heartbeated (the
//! [`Roster`]), within the lease timeout. So the leased actor's own heartbeats keep the lease
//! alive, and an id that an actor with a fixed `--actor-id` uses is never handed out. A
//! holder that asks again gets the id it has (after its process restarted, say), unless the
//! id went silent past the timeout and another holder took it.
//!
//! Leases live in memory. After a buffer-server restart the running actors' heartbeats
//! mark their ids as held again within a heartbeat or a reconnect; the service waits one
//! lease timeout after start before it grants any lease, so none goes out in between.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use crate::roster::Roster;

/// Most ids one request may lease from (`max`).
pub const MAX_LEASED_IDS: u32 = 1 << 16;

/// Why no id was leased.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LeaseError {
    #[error("holder: must be a non-empty name of at most 253 bytes (a pod or host name)")]
    Holder,
    #[error("max: {0} is not in 1..={MAX_LEASED_IDS}")]
    Max(u32),
    #[error(
        "every actor id 0..{max} is held by a live holder; a silent holder's id is freed \
         after {timeout_s} s (lease_timeout_s)"
    )]
    Full { max: u32, timeout_s: u64 },
}

#[derive(Debug)]
struct Lease {
    holder: String,
    /// When the holder last asked for it.
    asked: Instant,
}

#[derive(Debug)]
pub struct Leases {
    by_id: BTreeMap<u32, Lease>,
    timeout: Duration,
    /// When the server started: no lease goes out before `started + timeout`.
    started: Instant,
}

impl Leases {
    pub fn new(timeout: Duration, started: Instant) -> Self {
        Self {
            by_id: BTreeMap::new(),
            timeout,
            started,
        }
    }

    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// How long a request at `now` must wait for the start-up grace to pass (zero after it).
    pub fn grace_left(&self, now: Instant) -> Duration {
        (self.started + self.timeout).saturating_duration_since(now)
    }

    /// The id of `holder` (its own, or the lowest below `max` that is not live).
    pub fn grant(
        &mut self,
        holder: &str,
        max: u32,
        roster: &Roster,
        now: Instant,
    ) -> Result<u32, LeaseError> {
        if holder.is_empty() || holder.len() > 253 {
            return Err(LeaseError::Holder);
        }
        if max == 0 || max > MAX_LEASED_IDS {
            return Err(LeaseError::Max(max));
        }
        let own = self
            .by_id
            .iter()
            .find(|(_, lease)| lease.holder == holder)
            .map(|(&id, _)| id);
        if let Some(id) = own {
            if id < max {
                self.by_id.insert(id, lease(holder, now));
                return Ok(id);
            }
            // Asked with a smaller `max` than the id it had: it gets one in range instead.
            self.by_id.remove(&id);
        }
        let recent = |at: Instant| now.saturating_duration_since(at) <= self.timeout;
        let free = (0..max).find(|id| {
            let leased = self.by_id.get(id).is_some_and(|l| recent(l.asked));
            let beating = roster.last_beat(*id).is_some_and(recent);
            !leased && !beating
        });
        let Some(id) = free else {
            return Err(LeaseError::Full {
                max,
                timeout_s: self.timeout.as_secs(),
            });
        };
        self.by_id.insert(id, lease(holder, now));
        Ok(id)
    }
}

fn lease(holder: &str, now: Instant) -> Lease {
    Lease {
        holder: holder.to_owned(),
        asked: now,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lowest_free_id_own_id_again_and_heartbeats_keep_it() {
        let start = Instant::now();
        let timeout = Duration::from_secs(5);
        let mut leases = Leases::new(timeout, start);
        let mut roster = Roster::default();
        assert_eq!(leases.grace_left(start), timeout);
        // An actor with a fixed id 1 heartbeats: that id is not leased.
        roster.beat(1, 0, start);
        let ids: Vec<u32> = ["a", "b", "c"]
            .iter()
            .map(|h| leases.grant(h, 8, &roster, start).unwrap())
            .collect();
        assert_eq!(ids, [0, 2, 3]);
        assert_eq!(leases.grant("b", 8, &roster, start), Ok(2));
        // Past the timeout: the actors of "a" (id 0) and "c" (id 3) beat meanwhile; "b"
        // (id 2) and the fixed actor 1 went silent.
        let later = start + Duration::from_secs(6);
        roster.beat(0, 10, later);
        roster.beat(3, 10, later);
        assert_eq!(leases.grant("d", 8, &roster, later), Ok(1));
        assert_eq!(leases.grant("e", 8, &roster, later), Ok(2));
        // "b" comes back: its id is gone, it gets the next free one.
        assert_eq!(leases.grant("b", 8, &roster, later), Ok(4));
        assert_eq!(
            leases.grant("f", 5, &roster, later),
            Err(LeaseError::Full {
                max: 5,
                timeout_s: 5
            })
        );
        // A smaller max than its id: an id in range (all are silent by then).
        assert_eq!(leases.grant("b", 4, &roster, later + timeout * 2), Ok(0));
        assert_eq!(leases.grant("", 4, &roster, later), Err(LeaseError::Holder));
        assert_eq!(
            leases.grant("x", 0, &roster, later),
            Err(LeaseError::Max(0))
        );
    }
}
