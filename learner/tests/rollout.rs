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

/// Procgen Ninja, as a run plays it: the learner's initial weights published as bytes, an
/// actor's inference network (candle's graph over the whole batch) rebuilt from them, a
/// rollout of real frames, then a fused PPO update. Its first minibatch sees the policy
/// that collected the rollout, so the KL there (`behaviour_kl`) is float noise; a larger
/// one means actors and learner run different policies (weights, layout or scaling).
#[test]
fn procgen_actors_and_the_fused_learner_start_an_update_at_the_same_policy() {
    use headstart_envs::procgen::{Game, ProcgenOptions, ProcgenVecEnv};
    use headstart_learner::{Backend, BcConfig, Learner, LearnerConfig, PpoConfig};
    use headstart_policy::decode_weights;

    let mut learner = Learner::new(
        LearnerConfig {
            spec: ModelSpec::procgen(),
            ppo: PpoConfig::procgen(),
            bc: BcConfig {
                batch_size: 8,
                pretrain_steps: 0,
                bc_batches: 0,
            },
            seed: 3,
            backend: Backend::Fused,
        },
        &Device::Cpu,
    )
    .unwrap();
    let loaded = decode_weights(&learner.weights_bytes().unwrap(), &Device::Cpu).unwrap();
    let actor_net = Network::for_inference(&loaded.spec, &loaded.tensors, &Device::Cpu).unwrap();
    let mut env = ProcgenVecEnv::new(ProcgenOptions {
        num_levels: 200,
        ..ProcgenOptions::new(Game::Ninja, 4)
    })
    .unwrap();
    env.reset().unwrap();
    let mut episodes = Vec::new();
    let rollout = common::rollout_with_one_rng(
        &mut env,
        &actor_net,
        32,
        true,
        &mut seeded_rng(3, 2),
        &mut episodes,
    )
    .unwrap();
    let stats = learner.ppo_update(&rollout).unwrap();
    assert!(stats.behaviour_kl.abs() < 1e-5, "{stats:?}");
    // Not vacuous: the update itself moved the policy away from the behaviour one.
    assert!(
        stats.approx_kl > 10.0 * stats.behaviour_kl.abs(),
        "{stats:?}"
    );
}
