//! BeBold's intrinsic reward, as the paper's O2Dlh collection run uses it with RAPID
//! (`--im_type bebold --intrinsic_motivation 0.005`, docs/METHOD.md 1.6):
//!
//! - `r_int(t) = max(1/N(s_{t+1}) - 1/N(s_t), 0)`, given only the first time `s_{t+1}` is
//!   visited in its episode (the episode's first observation counts as visited);
//! - `N` counts every observation the agent has stepped from, over the whole run, and is
//!   updated once per rollout: this rollout's observations are counted first, then its
//!   rewards computed, so every count is at least 1;
//! - the reward PPO learns from is `(r + c * r_int) / (1 + c)`, `c` = 0.005.
//!
//! What this cannot see: the next observation of a rollout's last step (it is the next
//! rollout's first) and the final observation of an episode (the next row is the new
//! episode's reset), so those steps get no intrinsic reward. Counts live in memory: a
//! resumed learner starts them again (its updates then differ from an uninterrupted run).

use std::collections::{HashMap, HashSet};

use crate::rollout::Rollout;

#[derive(Debug, Clone)]
pub struct BeBold {
    /// Weight of the intrinsic reward (`c`).
    coef: f32,
    /// N(s) over every step of every rollout so far.
    counts: HashMap<Box<[u8]>, u64>,
    /// Per env slot: the observations visited in its current episode.
    visited: Vec<HashSet<Box<[u8]>>>,
}

impl BeBold {
    pub fn new(coef: f32) -> Self {
        Self {
            coef,
            counts: HashMap::new(),
            visited: Vec::new(),
        }
    }

    /// Distinct observations counted so far.
    pub fn distinct(&self) -> usize {
        self.counts.len()
    }

    /// Rewrites `rollout.rewards` to the shaped reward; returns the mean intrinsic reward.
    pub fn shape(&mut self, rollout: &mut Rollout) -> f64 {
        let (steps, envs, len) = (rollout.num_steps, rollout.num_envs, rollout.obs_len);
        let obs = |i: usize| &rollout.obs[i * len..(i + 1) * len];
        for i in 0..steps * envs {
            // A key is allocated only for an observation never seen before.
            match self.counts.get_mut(obs(i)) {
                Some(count) => *count += 1,
                None => {
                    self.counts.insert(obs(i).into(), 1);
                }
            }
        }
        if self.visited.len() != envs {
            self.visited = vec![HashSet::new(); envs];
        }
        let counts = &self.counts;
        let visited = &mut self.visited;
        let inverse = |o: &[u8]| 1.0 / counts[o] as f32;
        let mut total = 0.0f64;
        for t in 0..steps {
            for (e, seen) in visited.iter_mut().enumerate() {
                let i = t * envs + e;
                let here = obs(i);
                // A slot's first row in this run, or right after an episode ended: a new
                // episode starts here.
                if seen.is_empty() {
                    seen.insert(here.into());
                }
                let ended = rollout.terminated[i] || rollout.truncated[i];
                let mut intrinsic = 0.0;
                if !ended && t + 1 < steps {
                    let next = obs(i + envs);
                    if !seen.contains(next) {
                        seen.insert(next.into());
                        intrinsic = (inverse(next) - inverse(here)).max(0.0);
                    }
                }
                if ended {
                    seen.clear();
                }
                total += f64::from(intrinsic);
                rollout.rewards[i] =
                    (rollout.rewards[i] + self.coef * intrinsic) / (1.0 + self.coef);
            }
        }
        total / (steps * envs).max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One env, observations 1,2,1,3 | 4 (an episode ends at step 3), reward 1 at step 3.
    #[test]
    fn the_intrinsic_reward_of_a_hand_computed_rollout() {
        let mut rollout = Rollout::with_capacity(5, 1, 1);
        rollout.obs = vec![1, 2, 1, 3, 4];
        rollout.rewards = vec![0.0, 0.0, 0.0, 1.0, 0.0];
        rollout.terminated = vec![false, false, false, true, false];
        rollout.truncated = vec![false; 5];
        let mut bebold = BeBold::new(0.5);
        let mean = bebold.shape(&mut rollout);
        // N: 1 -> 2, 2 -> 1, 3 -> 1, 4 -> 1.
        // t0: 1 -> 2, first visit: max(1 - 1/2, 0) = 0.5
        // t1: 2 -> 1, already visited: 0
        // t2: 1 -> 3, first visit: max(1 - 1/2, 0) = 0.5
        // t3: the episode ends (its next observation is not in the rollout): 0
        // t4: the rollout's last step: 0
        let shaped = |r: f32, i: f32| (r + 0.5 * i) / 1.5;
        assert_eq!(
            rollout.rewards,
            vec![
                shaped(0.0, 0.5),
                shaped(0.0, 0.0),
                shaped(0.0, 0.5),
                shaped(1.0, 0.0),
                shaped(0.0, 0.0)
            ]
        );
        assert!((mean - 0.2).abs() < 1e-9);
        assert_eq!(bebold.distinct(), 4);
    }
}
