//! `headstart train --chaos SEED`: faults on purpose. After a pause drawn from a generator
//! seeded with SEED, one running role, drawn from the same generator (an actor, the
//! evaluator, the learner or the buffer server), gets SIGKILL; the supervisor restarts it as
//! after any crash. What is hit when depends on timing, but not what the run computes: a
//! sync run's weights are those of the same run without faults (`scripts/chaos.sh`).

use std::time::Duration;

use rand::Rng;
use rand::SeedableRng;
use rand_pcg::Pcg64;

use super::children::Role;
use crate::cmd::bad_input;

/// The kill schedule of a chaos run.
pub struct Chaos {
    rng: Pcg64,
    /// Milliseconds before each kill: drawn uniformly from `min..=max`.
    min_ms: u64,
    max_ms: u64,
    /// Kills so far.
    pub kills: u64,
}

impl Chaos {
    /// `pause` is `MIN..MAX` milliseconds (`--chaos-pause-ms`).
    pub fn new(seed: u64, pause: &str) -> anyhow::Result<Self> {
        let parsed = pause.split_once("..").and_then(|(a, b)| {
            Some((a.trim().parse::<u64>().ok()?, b.trim().parse::<u64>().ok()?))
        });
        let Some((min_ms, max_ms)) = parsed.filter(|&(a, b)| a >= 1 && a <= b) else {
            return Err(bad_input(format!(
                "--chaos-pause-ms {pause:?}: expected MIN..MAX milliseconds, 1 <= MIN <= MAX"
            )));
        };
        Ok(Self {
            rng: Pcg64::seed_from_u64(seed),
            min_ms,
            max_ms,
            kills: 0,
        })
    }

    /// The pause before the next kill.
    pub fn pause(&mut self) -> Duration {
        Duration::from_millis(self.rng.random_range(self.min_ms..=self.max_ms))
    }

    /// The role to kill among `running` (the demos submission is never one); None when
    /// none runs.
    pub fn pick(&mut self, running: &[Role]) -> Option<Role> {
        let targets: Vec<Role> = running
            .iter()
            .copied()
            .filter(|role| *role != Role::Submit)
            .collect();
        if targets.is_empty() {
            return None;
        }
        let kill = targets[self.rng.random_range(0..targets.len())];
        self.kills += 1;
        Some(kill)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_is_a_function_of_the_seed() {
        let running = [
            Role::Server,
            Role::Learner,
            Role::Actor(0),
            Role::Actor(1),
            Role::Evaluator,
        ];
        let draw = |seed| {
            let mut chaos = Chaos::new(seed, "10..20").unwrap();
            (0..50)
                .map(|_| (chaos.pause(), chaos.pick(&running).unwrap()))
                .collect::<Vec<_>>()
        };
        let first = draw(3);
        assert_eq!(first, draw(3));
        assert_ne!(first, draw(4));
        assert!(
            first
                .iter()
                .all(|(p, _)| (10..=20).contains(&(p.as_millis() as u64)))
        );
        for role in running {
            assert!(
                first.iter().any(|(_, r)| *r == role),
                "{role:?} never drawn"
            );
        }
        assert_eq!(Chaos::new(0, "5..5").unwrap().pick(&[Role::Submit]), None);
        for bad in ["", "5", "0..3", "9..2", "a..b"] {
            assert!(Chaos::new(0, bad).is_err(), "{bad}");
        }
    }
}
