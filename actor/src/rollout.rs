//! The rollout core: pure and synchronous (no network), shared by actors and usable by the
//! serial mode. Steps the envs for `steps` steps with one policy version and returns the
//! rollout chunk plus every episode that finished in it.

use headstart_envs::{EpisodeRecord, VecEnv};
use headstart_proto::v1::{Episode, EpisodeSource, RolloutChunk};

use crate::error::ActorError;
use crate::policy::Policy;
use crate::slots::Slots;

/// One rollout: the chunk for the learner, the finished episodes for the demos table, and
/// the env's own records of those episodes (same order).
#[derive(Debug, Clone, PartialEq)]
pub struct Collected {
    pub chunk: RolloutChunk,
    pub episodes: Vec<Episode>,
    pub records: Vec<EpisodeRecord>,
}

/// Steps `env` (already reset) `steps` times with `policy`, sampling slot `e`'s actions from
/// `slots.rngs[e]`.
///
/// - Per-step arrays are step-major then env-major (`t * E + e`), as `RolloutChunk` says.
/// - `truncation_values` holds V(final observation) at steps that hit the time limit (0
///   elsewhere); `bootstrap_values` holds V of the observation after the last step.
/// - An episode's `policy_version` is the version that took its last step (episodes span
///   rollouts, and so versions).
pub fn collect_rollout(
    env: &mut dyn VecEnv,
    policy: &Policy,
    slots: &mut Slots,
    steps: usize,
) -> Result<Collected, ActorError> {
    let n = env.num_envs();
    let obs_len = slots.info.obs_len();
    if n != slots.len() || env.obs_shape().iter().product::<usize>() != obs_len {
        return Err(ActorError::Config(format!(
            "{} env slots with {:?} observations, but the actor tracks {} slots of {:?}",
            n,
            env.obs_shape(),
            slots.len(),
            slots.info.obs_shape
        )));
    }
    if steps == 0 {
        return Err(ActorError::Config("a rollout needs at least 1 step".into()));
    }
    policy.check_fits(obs_len, env.num_actions())?;
    let total = steps * n;
    let mut chunk = RolloutChunk {
        policy_version: policy.version(),
        actor_id: slots.actor_id,
        env_slots: slots.global.clone(),
        num_steps: steps as u32,
        env_id: slots.info.env_id.clone(),
        obs_spec: Some(slots.info.obs_spec()),
        sequence: slots.next_sequence,
        ..Default::default()
    };
    let mut observations = Vec::with_capacity(total * obs_len);
    let mut actions = Vec::with_capacity(total);
    chunk.log_probs.reserve(total);
    chunk.values.reserve(total);
    chunk.rewards.reserve(total);
    chunk.dones.reserve(total);
    chunk.truncated.reserve(total);
    chunk.truncation_values.reserve(total);
    chunk.level_seeds.reserve(total);
    let mut episodes = Vec::new();
    let mut records = Vec::new();

    for _ in 0..steps {
        let obs = env.observations();
        let act = policy.act(obs, &mut slots.rngs)?;
        observations.extend_from_slice(obs);
        for (e, episode) in slots.episodes.iter_mut().enumerate() {
            episode
                .observations
                .extend_from_slice(&obs[e * obs_len..(e + 1) * obs_len]);
        }
        // The level each step belongs to, read before the step auto-resets a slot.
        chunk.level_seeds.extend_from_slice(env.level_seeds());
        let levels: Vec<u64> = env.level_seeds().to_vec();
        env.step(&act.actions)?;

        actions.extend_from_slice(&act.actions);
        chunk.log_probs.extend_from_slice(&act.log_probs);
        chunk.values.extend_from_slice(&act.values);
        chunk.rewards.extend_from_slice(env.rewards());
        let mut ended = Vec::new();
        let mut cut = Vec::new();
        for e in 0..n {
            let terminated = env.terminated()[e];
            let truncated = env.truncated()[e] && !terminated;
            chunk.dones.push(terminated || truncated);
            chunk.truncated.push(truncated);
            if terminated || truncated {
                ended.push(e);
            }
            if truncated {
                cut.push(e);
            }
        }
        let mut truncation_values = vec![0f32; n];
        if !cut.is_empty() {
            for (&e, v) in cut
                .iter()
                .zip(policy.values(&env.final_observations(&cut))?)
            {
                truncation_values[e] = v;
            }
        }
        chunk
            .truncation_values
            .extend_from_slice(&truncation_values);

        for (e, episode) in slots.episodes.iter_mut().enumerate() {
            episode.actions.push(act.actions[e]);
            episode.rewards.push(env.rewards()[e]);
        }
        // The env reports finished episodes in slot order, one per slot that ended.
        let finished = env.finished_episodes();
        if finished.len() != ended.len() {
            return Err(ActorError::Internal(format!(
                "the env reported {} finished episodes for {} ended slots",
                finished.len(),
                ended.len()
            )));
        }
        for (&e, record) in ended.iter().zip(finished) {
            let partial = std::mem::take(&mut slots.episodes[e]);
            episodes.push(Episode {
                env_id: slots.info.env_id.clone(),
                level_seed: levels[e],
                rng: slots.info.rng as i32,
                action_order: slots.info.action_order as i32,
                obs_spec: Some(slots.info.obs_spec()),
                observations: partial.observations.into(),
                actions: partial.actions.into(),
                rewards: partial.rewards,
                terminated: env.terminated()[e],
                truncated: chunk.truncated[chunk.truncated.len() - n + e],
                policy_version: policy.version(),
                source: EpisodeSource::Online as i32,
                actor_id: slots.actor_id,
            });
            records.push(*record);
        }
    }
    chunk.bootstrap_values = policy.values(env.observations())?;
    chunk.observations = observations.into();
    chunk.actions = actions.into();
    slots.next_sequence += 1;
    Ok(Collected {
        chunk,
        episodes,
        records,
    })
}
