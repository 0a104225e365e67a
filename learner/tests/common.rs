//! Helpers shared by the learner's integration tests.
#![allow(dead_code)]

use headstart_envs::minigrid::{
    ActionOrder, MiniGridVecEnv, RngKind, SeedRange, Task, VecEnvConfig,
};
use headstart_envs::{EpisodeRecord, VecEnv};
use headstart_learner::serial::SerialConfig;
use headstart_learner::{BcConfig, LearnerConfig, LearnerError, PpoConfig, Rollout};
use headstart_policy::ModelSpec;
use headstart_policy::Network;
use rand_pcg::Pcg64;

pub fn minigrid_env(task: &str, num_envs: usize, seed: u64) -> MiniGridVecEnv {
    MiniGridVecEnv::new(VecEnvConfig {
        task: Task::from_id(task).unwrap(),
        rng_kind: RngKind::Numpy,
        action_order: ActionOrder::Upstream,
        num_envs,
        levels: SeedRange::new(0, 10_000).unwrap(),
        sampler_seed: seed,
        first_slot: 0,
    })
    .unwrap()
}

pub fn serial_config(
    seed: u64,
    lr: f64,
    steps_per_update: usize,
    max_frames: u64,
    bc: BcConfig,
) -> SerialConfig {
    SerialConfig {
        learner: LearnerConfig {
            spec: ModelSpec::minigrid(),
            ppo: PpoConfig {
                lr,
                ..PpoConfig::minigrid()
            },
            bc,
            seed,
            backend: Default::default(),
        },
        steps_per_update,
        max_frames,
    }
}

/// Steps `env` for `num_steps` with actions sampled from `net`, every env's from the one
/// seeded `rng` (unlike an actor, whose env slots each have their own generator), recording
/// a [`Rollout`]; finished episodes are appended to `episodes`. The env must have been reset.
/// A test fixture: the learner's tests need rollouts, not the actor's exact action streams.
pub fn rollout_with_one_rng(
    env: &mut dyn VecEnv,
    net: &Network,
    num_steps: usize,
    bootstrap_on_timeout: bool,
    rng: &mut Pcg64,
    episodes: &mut Vec<EpisodeRecord>,
) -> Result<Rollout, LearnerError> {
    let n = env.num_envs();
    let obs_len: usize = env.obs_shape().iter().product();
    if obs_len != net.spec().obs_len() || env.num_actions() != net.spec().num_actions() {
        return Err(LearnerError::Rollout(format!(
            "env observations ({obs_len} bytes, {} actions) do not fit the model ({} bytes, {} actions)",
            env.num_actions(),
            net.spec().obs_len(),
            net.spec().num_actions()
        )));
    }
    let mut r = Rollout::with_capacity(num_steps, n, obs_len);
    for _ in 0..num_steps {
        let obs = env.observations();
        r.obs.extend_from_slice(obs);
        // Actions drawn on the host from the seeded RNG (never candle's unseedable one).
        let act = net.act(obs, rng)?;
        env.step(&act.actions)?;
        r.actions.extend_from_slice(&act.actions);
        r.log_probs.extend_from_slice(&act.log_probs);
        r.values.extend_from_slice(&act.values);
        r.rewards.extend_from_slice(env.rewards());
        r.terminated.extend_from_slice(env.terminated());
        r.truncated.extend_from_slice(env.truncated());
        // Time-out bootstrap needs V of the observation the episode was cut at (the env has
        // already auto-reset the slot, so it comes from `final_observation`).
        let mut trunc_values = vec![0f32; n];
        if bootstrap_on_timeout {
            let cut: Vec<usize> = (0..n)
                .filter(|&e| env.truncated()[e] && !env.terminated()[e])
                .collect();
            if !cut.is_empty() {
                let v = net.values(&env.final_observations(&cut))?;
                for (k, &e) in cut.iter().enumerate() {
                    trunc_values[e] = v[k];
                }
            }
        }
        r.truncation_values.extend_from_slice(&trunc_values);
        episodes.extend_from_slice(env.finished_episodes());
    }
    r.last_values = net.values(env.observations())?;
    Ok(r)
}
