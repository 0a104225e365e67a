//! What the actor's integration tests share: fixed weights, and a reset env with its slots
//! built the way the actor's `run` builds them.

use candle_core::Device;
use headstart_actor::{ActorConfig, Policy, Slots, build_env, slot_rng};
use headstart_envs::VecEnv;
use headstart_policy::{ModelSpec, Params, encode_weights};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// The MiniGrid network's weights from `init_seed`, published as `version`.
pub fn policy(version: u64, init_seed: u64) -> Policy {
    let spec = ModelSpec::minigrid();
    let params = Params::init(&spec, &mut Pcg64::seed_from_u64(init_seed), &Device::Cpu).unwrap();
    let bytes = encode_weights(&spec, version, &params.tensor_map()).unwrap();
    Policy::from_safetensors(version, &bytes).unwrap()
}

/// A reset env and its slots, as `run` builds them.
pub fn actor(config: &ActorConfig) -> (Box<dyn VecEnv + Send>, Slots) {
    let (mut env, info) = build_env(config).unwrap();
    env.reset().unwrap();
    let seed = config.seed;
    let slots = Slots::new(
        info,
        config.actor_id,
        config.first_slot().unwrap(),
        config.num_envs,
        |slot| slot_rng(seed, slot),
    );
    (env, slots)
}
