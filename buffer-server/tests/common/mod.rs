//! Small episodes for the table tests: one-byte observations, so an episode is written as
//! its observation values.

#![allow(dead_code)]

pub mod server;

use headstart_proto::v1::{Episode, ObsDtype, ObsSpec};

pub const ENV: &str = "MiniGrid-Test-v0";

/// An episode on `level` with these observations; every reward is 0 except the last, which
/// is `ret`. Actions are `t % 7`.
pub fn episode(level: u64, obs: &[u8], ret: f32) -> Episode {
    let steps = obs.len();
    let mut rewards = vec![0.0; steps];
    rewards[steps - 1] = ret;
    Episode {
        env_id: ENV.into(),
        level_seed: level,
        obs_spec: Some(ObsSpec {
            shape: vec![1],
            dtype: ObsDtype::U8 as i32,
        }),
        observations: obs.to_vec().into(),
        actions: (0..steps)
            .map(|t| (t % 7) as u8)
            .collect::<Vec<u8>>()
            .into(),
        rewards,
        terminated: true,
        ..Episode::default()
    }
}
