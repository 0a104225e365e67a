//! The evaluator core: play a fixed number of episodes per env slot on held-out test levels
//! and report the mean return and the success rate (pure, synchronous, no network).

use headstart_envs::VecEnv;
use rand_pcg::Pcg64;
use serde::Serialize;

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

/// Resets `env` and plays until every slot has finished `episodes_per_slot` episodes (later
/// ones are ignored, so fast levels are not over-counted), actions sampled from `rngs[e]`.
pub fn evaluate(
    env: &mut dyn VecEnv,
    policy: &Policy,
    rngs: &mut [Pcg64],
    episodes_per_slot: usize,
) -> Result<Evaluation, ActorError> {
    let n = env.num_envs();
    if episodes_per_slot == 0 || rngs.len() != n {
        return Err(ActorError::Config(format!(
            "evaluation of {episodes_per_slot} episodes per slot over {n} envs with {} generators",
            rngs.len()
        )));
    }
    policy.check_fits(env.obs_shape().iter().product(), env.num_actions())?;
    env.reset()?;
    let mut done = vec![0usize; n];
    let mut per_slot: Vec<Vec<(f64, bool, u32, u64)>> = vec![Vec::new(); n];
    while done.iter().any(|&d| d < episodes_per_slot) {
        let act = policy.act(env.observations(), rngs)?;
        env.step(&act.actions)?;
        let ended = (0..n).filter(|&e| env.terminated()[e] || env.truncated()[e]);
        // The env reports finished episodes in slot order, one per slot that ended.
        for (e, record) in ended.zip(env.finished_episodes()) {
            if done[e] < episodes_per_slot {
                per_slot[e].push((
                    record.episode_return,
                    record.success,
                    record.length,
                    record.level_seed,
                ));
            }
            done[e] += 1;
        }
    }
    let all: Vec<_> = per_slot.into_iter().flatten().collect();
    let count = all.len() as f64;
    Ok(Evaluation {
        policy_version: policy.version(),
        episodes: all.len(),
        mean_return: all.iter().map(|r| r.0).sum::<f64>() / count,
        success_rate: all.iter().filter(|r| r.1).count() as f64 / count,
        mean_length: all.iter().map(|r| f64::from(r.2)).sum::<f64>() / count,
        levels: all.iter().map(|r| r.3).collect(),
    })
}
