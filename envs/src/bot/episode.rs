//! Recording one demonstration episode: reset a level, act, keep every observation,
//! action (in the env's action order) and reward.

use std::collections::VecDeque;

use rand::Rng;
use rand_pcg::Pcg64;

use super::{BotError, plan};
use crate::minigrid::{Action, IMAGE_BYTES, MiniGridEnv, NUM_ACTIONS};

/// Who picks the actions.
pub enum DemoPolicy<'a> {
    /// The planner; with probability `epsilon` a uniformly random action instead (then the
    /// planner replans from wherever that left it). `epsilon = 0` is the pure expert.
    Expert {
        epsilon: f64,
        rng: &'a mut Pcg64,
        max_states: usize,
    },
    /// Uniformly random actions until the episode ends (the paper's Buffer_1ep_random).
    Random { rng: &'a mut Pcg64 },
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedEpisode {
    pub level_seed: u64,
    /// `len * 147` bytes: the observation each action was taken in.
    pub obs: Vec<u8>,
    /// Indices in the env's action order.
    pub actions: Vec<u8>,
    pub rewards: Vec<f32>,
    pub terminated: bool,
    pub truncated: bool,
    /// Positive reward at the end (goal reached / target picked up).
    pub success: bool,
    /// Actions chosen at random (epsilon noise or the random policy).
    pub random_actions: u32,
}

/// Resets `env` to `level_seed` and plays one episode to its end.
///
/// For the expert, a level with no plan from its start is an error (nothing to
/// demonstrate); after a random detour without any way back to winning it keeps acting
/// randomly until the time limit, as a noisy demonstrator would.
pub fn run_episode(
    env: &mut MiniGridEnv,
    level_seed: u64,
    policy: &mut DemoPolicy<'_>,
) -> Result<RecordedEpisode, BotError> {
    if let DemoPolicy::Expert { epsilon, .. } = policy
        && !(0.0..=1.0).contains(epsilon)
    {
        return Err(BotError::InvalidOption(format!(
            "epsilon {epsilon} is not in [0, 1]"
        )));
    }
    env.reset(level_seed)?;
    let mut planned: VecDeque<Action> = match policy {
        DemoPolicy::Expert { max_states, .. } => plan(env, *max_states)?.into(),
        DemoPolicy::Random { .. } => VecDeque::new(),
    };
    // The plan is only trusted while nothing random has happened since it was made.
    let mut plan_valid = true;
    // Set once replanning found nothing: searching again every step would only repeat that.
    let mut stranded = false;
    let order = env.action_order();
    let mut episode = RecordedEpisode {
        level_seed,
        obs: Vec::new(),
        actions: Vec::new(),
        rewards: Vec::new(),
        terminated: false,
        truncated: false,
        success: false,
        random_actions: 0,
    };
    let mut image = [0u8; IMAGE_BYTES];
    loop {
        env.write_image(&mut image);
        episode.obs.extend_from_slice(&image);
        let action_index = match policy {
            DemoPolicy::Random { rng } => {
                episode.random_actions += 1;
                rng.random_range(0..NUM_ACTIONS as u8)
            }
            DemoPolicy::Expert {
                epsilon,
                rng,
                max_states,
            } => {
                if stranded || (*epsilon > 0.0 && rng.random_bool(*epsilon)) {
                    episode.random_actions += 1;
                    plan_valid = false;
                    rng.random_range(0..NUM_ACTIONS as u8)
                } else {
                    if !plan_valid || planned.is_empty() {
                        planned = plan(env, *max_states)
                            .map(VecDeque::from)
                            .unwrap_or_default();
                        plan_valid = true;
                    }
                    match planned.pop_front() {
                        Some(action) => order.encode(action),
                        None => {
                            // Stranded by an earlier random action: keep acting randomly.
                            episode.random_actions += 1;
                            stranded = true;
                            rng.random_range(0..NUM_ACTIONS as u8)
                        }
                    }
                }
            }
        };
        let outcome = env.step(action_index)?;
        episode.actions.push(action_index);
        episode.rewards.push(outcome.reward as f32);
        if outcome.terminated || outcome.truncated {
            episode.terminated = outcome.terminated;
            episode.truncated = outcome.truncated;
            episode.success = outcome.reward > 0.0;
            return Ok(episode);
        }
    }
}
