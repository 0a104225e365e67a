//! Rollout collection against the real MiniGrid vector env: stored log-probs and values are
//! the network's at the stored observations, and time-outs carry V(final observation) only
//! when bootstrapping is switched on.

mod common;

use candle_core::{D, Device};
use candle_nn::ops::log_softmax;
use headstart_envs::VecEnv;
use headstart_envs::minigrid::{
    ActionOrder, MiniGridVecEnv, RngKind, SeedRange, Task, VecEnvConfig,
};
use headstart_learner::seeded_rng;
use headstart_policy::{ModelSpec, Network, Params};

fn short_env() -> MiniGridVecEnv {
    // A 5-step time limit so that episodes time out inside the rollout.
    let task = Task::from_id("DoorKey-5x5")
        .unwrap()
        .with_max_steps(5)
        .unwrap();
    let mut env = MiniGridVecEnv::new(VecEnvConfig {
        task,
        rng_kind: RngKind::Numpy,
        action_order: ActionOrder::Upstream,
        num_envs: 3,
        levels: SeedRange::new(0, 100).unwrap(),
        sampler_seed: 5,
        first_slot: 0,
    })
    .unwrap();
    env.reset().unwrap();
    env
}

#[test]
fn stored_quantities_are_the_networks_and_timeouts_bootstrap_only_when_asked() {
    let dev = Device::Cpu;
    let spec = ModelSpec::minigrid();
    let params = Params::init(&spec, &mut seeded_rng(1, 1), &dev).unwrap();
    let net = Network::new(&spec, &params.tensor_map(), &dev).unwrap();
    for bootstrap in [false, true] {
        let mut env = short_env();
        let mut episodes = Vec::new();
        let r = common::rollout_with_one_rng(
            &mut env,
            &net,
            12,
            bootstrap,
            &mut seeded_rng(2, 3),
            &mut episodes,
        )
        .unwrap();
        r.validate(7).unwrap();
        assert_eq!(r.len(), 36);
        // Recompute log pi(a|s) and V(s) at the stored observations.
        let out = net.forward(&net.obs_tensor(&r.obs).unwrap()).unwrap();
        let logp: Vec<Vec<f32>> = log_softmax(&out.logits, D::Minus1)
            .unwrap()
            .to_vec2()
            .unwrap();
        let values: Vec<f32> = out.values.to_vec1().unwrap();
        for i in 0..r.len() {
            let want = logp[i][r.actions[i] as usize];
            assert!(
                (r.log_probs[i] - want).abs() < 1e-5,
                "log-prob row {i}: {} vs {want}",
                r.log_probs[i]
            );
            assert!((r.values[i] - values[i]).abs() < 1e-5, "value row {i}");
        }
        let truncated = r
            .truncated
            .iter()
            .zip(&r.terminated)
            .filter(|(t, d)| **t && !**d)
            .count();
        assert!(
            truncated >= 6,
            "a 5-step limit over 12 steps should time out every env twice"
        );
        assert_eq!(
            episodes.len(),
            r.terminated
                .iter()
                .zip(&r.truncated)
                .filter(|(a, b)| **a || **b)
                .count()
        );
        for i in 0..r.len() {
            let cut = r.truncated[i] && !r.terminated[i];
            if bootstrap && cut {
                assert_ne!(
                    r.truncation_values[i], 0.0,
                    "row {i} should carry V(final obs)"
                );
            } else {
                assert_eq!(r.truncation_values[i], 0.0, "row {i}");
            }
        }
    }
}
