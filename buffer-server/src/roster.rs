//! Which actors are alive and how many frames they produced, from their heartbeats.
//!
//! A heartbeat carries the frames its actor process stepped since it started. A restarted
//! actor (same id, new process) counts from 0 again, so the run's total keeps what the
//! previous process of that id had reported: frames never go backwards when an actor dies.

use std::collections::HashMap;
use std::time::{Duration, Instant};

#[derive(Debug, Default)]
pub struct Roster {
    /// Per actor id: when it last beat, and its process's frames so far.
    actors: HashMap<u32, (Instant, u64)>,
    /// Frames of actor processes that have since been replaced by a restarted one.
    retired_frames: u64,
}

impl Roster {
    pub fn beat(&mut self, actor_id: u32, frames: u64, now: Instant) {
        let seen = self.actors.entry(actor_id).or_insert((now, 0));
        if frames < seen.1 {
            // A new process behind the same id: its count started over.
            self.retired_frames += seen.1;
        }
        *seen = (now, frames);
    }

    /// Actors whose last heartbeat is at most `timeout` old.
    pub fn alive(&self, timeout: Duration, now: Instant) -> u32 {
        self.actors
            .values()
            .filter(|(at, _)| now.saturating_duration_since(*at) <= timeout)
            .count() as u32
    }

    /// When `actor_id` last beat (None: never since this server started).
    pub fn last_beat(&self, actor_id: u32) -> Option<Instant> {
        self.actors.get(&actor_id).map(|&(at, _)| at)
    }

    /// Frames of every actor process this server has heard from.
    pub fn frames(&self) -> u64 {
        self.retired_frames + self.actors.values().map(|&(_, f)| f).sum::<u64>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restarted_actor_adds_to_the_frames_and_silence_ends_liveness() {
        let start = Instant::now();
        let mut roster = Roster::default();
        roster.beat(0, 100, start);
        roster.beat(1, 50, start);
        roster.beat(0, 180, start);
        assert_eq!(roster.frames(), 230);
        // Actor 1 killed and restarted: its new process reports from 0.
        roster.beat(1, 10, start);
        assert_eq!(roster.frames(), 240);
        let later = start + Duration::from_secs(10);
        roster.beat(1, 20, later);
        assert_eq!(roster.alive(Duration::from_secs(5), later), 1);
        assert_eq!(roster.alive(Duration::from_secs(30), later), 2);
        assert_eq!(roster.frames(), 250);
    }
}
