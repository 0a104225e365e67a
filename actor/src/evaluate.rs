//! The evaluation core: play a policy on levels the caller fixes and report the mean
//! return, the success rate and the length (pure, synchronous, no network).
//!
//! [`evaluate_levels`] serves the evaluator role (every version on the same test episodes),
//! `headstart eval` and the learner's BC-only evaluation: episode `i` plays a level the
//! caller fixes, its actions from its own generator, sampled or greedy, so its results do
//! not depend on how many run at once or on what was played before.

use headstart_envs::minigrid::SeedRange;
use headstart_policy::eval_slot_rng;
use rand_pcg::Pcg64;
use serde::Serialize;

use crate::env::BoxedEnv;
use crate::error::ActorError;
use crate::policy::Policy;

/// Test return and success of one policy version.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    pub policy_version: u64,
    pub episodes: usize,
    pub mean_return: f64,
    pub success_rate: f64,
    pub mean_length: f64,
    /// Level of every counted episode, slot by slot.
    pub levels: Vec<u64>,
}

/// One counted episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// The level it was played on.
    pub level: u64,
    pub episode_return: f64,
    pub success: bool,
    pub length: u32,
}

impl Evaluation {
    /// The summary of `episodes`, in their order, played by policy `policy_version` (means
    /// are NaN when there are none).
    pub fn of(policy_version: u64, episodes: &[EpisodeResult]) -> Self {
        let count = episodes.len() as f64;
        Self {
            policy_version,
            episodes: episodes.len(),
            mean_return: episodes.iter().map(|r| r.episode_return).sum::<f64>() / count,
            success_rate: episodes.iter().filter(|r| r.success).count() as f64 / count,
            mean_length: episodes.iter().map(|r| f64::from(r.length)).sum::<f64>() / count,
            levels: episodes.iter().map(|r| r.level).collect(),
        }
    }
}

/// How an evaluation picks its actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ActionChoice {
    /// Drawn from the policy (the stochastic policy, as the paper evaluates it).
    #[default]
    Sampled,
    /// The most likely action (ties: the lowest index).
    Greedy,
}

/// The level of episode `episode` when episodes are spread over `levels`: `start + (episode
/// mod count)`, so `count` or more episodes play every level of the range, and fewer play
/// its first levels.
pub fn episode_level(levels: SeedRange, episode: usize) -> u64 {
    levels.start + (episode as u64) % levels.count
}

/// The levels of `episodes` episodes spread over `levels` ([`episode_level`]).
pub fn spread_levels(levels: SeedRange, episodes: usize) -> Vec<u64> {
    (0..episodes).map(|i| episode_level(levels, i)).collect()
}

/// Plays episode `i` on level `levels[i]` for every `i`, up to `parallel` episodes at once
/// (one forward pass over all of them per step), and returns every episode's result in
/// episode order. `level_env(level)` builds a one-slot env that plays only `level`
/// ([`crate::env::build_level_env`]); a fresh one per episode. Sampled actions of episode
/// `i` come from `eval_slot_rng(seed, i)`, so an episode's result depends on the policy, its
/// level, the seed and the choice of actions, not on the episodes played beside it (up to
/// the rounding of a batched forward pass).
pub fn evaluate_levels(
    policy: &Policy,
    levels: &[u64],
    parallel: usize,
    seed: u64,
    choice: ActionChoice,
    mut level_env: impl FnMut(u64) -> Result<BoxedEnv, ActorError>,
) -> Result<Vec<EpisodeResult>, ActorError> {
    if levels.is_empty() || parallel == 0 || u32::try_from(levels.len()).is_err() {
        return Err(ActorError::Config(format!(
            "evaluation of {} episodes, {parallel} at a time",
            levels.len()
        )));
    }
    /// An episode being played: its index and its env.
    struct Running {
        episode: usize,
        env: BoxedEnv,
    }
    let mut start = |episode: usize| -> Result<(Running, Pcg64), ActorError> {
        let mut env = level_env(levels[episode])?;
        if env.num_envs() != 1 {
            return Err(ActorError::Internal(format!(
                "a level env has {} slots, not 1",
                env.num_envs()
            )));
        }
        policy.check_fits(env.obs_shape().iter().product(), env.num_actions())?;
        env.reset()?;
        let rng = eval_slot_rng(seed, episode as u32);
        Ok((Running { episode, env }, rng))
    };
    let mut results: Vec<Option<EpisodeResult>> = vec![None; levels.len()];
    let mut running = Vec::with_capacity(parallel);
    let mut rngs = Vec::with_capacity(parallel);
    let mut next = 0;
    while running.len() < parallel && next < levels.len() {
        let (slot, rng) = start(next)?;
        running.push(slot);
        rngs.push(rng);
        next += 1;
    }
    let mut obs = Vec::new();
    while !running.is_empty() {
        obs.clear();
        for slot in &running {
            obs.extend_from_slice(slot.env.observations());
        }
        let act = match choice {
            ActionChoice::Sampled => policy.act(&obs, &mut rngs)?,
            ActionChoice::Greedy => policy.act_greedy(&obs)?,
        };
        let mut ended = Vec::new();
        for (e, slot) in running.iter_mut().enumerate() {
            slot.env.step(&act.actions[e..e + 1])?;
            if let Some(record) = slot.env.finished_episodes().first() {
                results[slot.episode] = Some(EpisodeResult {
                    level: levels[slot.episode],
                    episode_return: record.episode_return,
                    success: record.success,
                    length: record.length,
                });
                ended.push(e);
            }
        }
        // Finished slots take the next episode in place, or leave (from the back, so the
        // indices still hold).
        for &e in ended.iter().rev() {
            if next < levels.len() {
                let (slot, rng) = start(next)?;
                running[e] = slot;
                rngs[e] = rng;
                next += 1;
            } else {
                running.remove(e);
                rngs.remove(e);
            }
        }
    }
    Ok(results
        .into_iter()
        .map(|r| r.expect("every episode was played to its end"))
        .collect())
}
