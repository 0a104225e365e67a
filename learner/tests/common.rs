//! Helpers shared by the learner's integration tests.
#![allow(dead_code)]

use headstart_envs::minigrid::{
    ActionOrder, MiniGridVecEnv, RngKind, SeedRange, Task, VecEnvConfig,
};
use headstart_learner::serial::SerialConfig;
use headstart_learner::{BcConfig, LearnerConfig, PpoConfig};
use headstart_policy::ModelSpec;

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
        },
        steps_per_update,
        max_frames,
    }
}
