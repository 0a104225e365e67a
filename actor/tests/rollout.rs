//! The rollout and evaluation cores against a real MiniGrid vector env with fixed weights:
//! shapes, values against the critic, episodes against the env's records, determinism, and
//! independence from how the env slots are split across actors.

mod common;

use candle_core::Device;
use common::{actor, policy};
use headstart_actor::{
    ActionChoice, ActorConfig, Collected, Evaluation, Policy, Role, build_level_env,
    collect_rollout, evaluate_levels, spread_levels,
};
use headstart_envs::minigrid::SeedRange;
use headstart_policy::{ModelSpec, Params, encode_weights};
use prost::Message;
use rand::SeedableRng;
use rand_pcg::Pcg64;

const TASK: &str = "MiniGrid-Empty-5x5-v0";

fn config(num_envs: usize, first_slot: u32, seed: u64) -> ActorConfig {
    let mut config = ActorConfig::rollout("grpc://127.0.0.1:1", TASK, num_envs, 0, seed);
    config.first_slot = Some(first_slot);
    config.train_levels = SeedRange::new(0, 50).unwrap();
    config
}

fn rollouts(config: &ActorConfig, policy: &Policy, steps: &[usize]) -> Vec<Collected> {
    let (mut env, mut slots) = actor(config);
    steps
        .iter()
        .map(|&s| collect_rollout(env.as_mut(), policy, &mut slots, s).unwrap())
        .collect()
}

/// Slot `e`'s column of a step-major, env-major array.
fn column<T: Clone>(values: &[T], envs: usize, e: usize, width: usize) -> Vec<T> {
    values
        .chunks_exact(envs * width)
        .flat_map(|row| row[e * width..(e + 1) * width].to_vec())
        .collect()
}

#[test]
fn chunk_has_the_declared_shape_and_the_critic_values() {
    let policy = policy(3, 1);
    let config = config(4, 8, 11);
    let (mut env, mut slots) = actor(&config);
    let steps = 120;
    let first = collect_rollout(env.as_mut(), &policy, &mut slots, steps).unwrap();
    let c = &first.chunk;
    let n = steps * 4;
    assert_eq!(c.policy_version, 3);
    assert_eq!(c.env_slots, vec![8, 9, 10, 11]);
    assert_eq!(c.num_steps as usize, steps);
    assert_eq!(c.env_id, "MiniGrid-Empty-5x5-v0");
    assert_eq!(c.obs_spec.as_ref().unwrap().shape, vec![7, 7, 3]);
    assert_eq!(c.sequence, 0);
    assert_eq!(c.observations.len(), n * 147);
    for len in [
        c.actions.len(),
        c.log_probs.len(),
        c.values.len(),
        c.rewards.len(),
        c.dones.len(),
        c.truncated.len(),
        c.truncation_values.len(),
        c.level_seeds.len(),
    ] {
        assert_eq!(len, n);
    }
    assert!(c.actions.iter().all(|&a| a < 7));
    assert!(c.log_probs.iter().all(|&lp| lp <= 0.0 && lp.is_finite()));
    assert!(c.level_seeds.iter().all(|&s| s < 50));
    // Empty-5x5 times out after 100 steps: 120 steps of a random policy must end episodes.
    assert!(c.dones.iter().any(|&d| d));
    for i in 0..n {
        assert!(!c.truncated[i] || c.dones[i], "truncated implies done");
        if !c.truncated[i] {
            assert_eq!(c.truncation_values[i], 0.0);
        }
    }
    // Values are the critic on the recorded observations, step by step.
    let net = policy.network();
    for t in 0..steps {
        let obs = &c.observations[t * 4 * 147..(t + 1) * 4 * 147];
        let v: Vec<f32> = net
            .forward(&net.obs_tensor(obs).unwrap())
            .unwrap()
            .values
            .to_vec1()
            .unwrap();
        let recorded = &c.values[t * 4..(t + 1) * 4];
        // The actor's own inference path exactly, candle's graph to rounding.
        assert_eq!(recorded, policy.values(obs).unwrap().as_slice(), "step {t}");
        for (a, b) in recorded.iter().zip(&v) {
            assert!(
                (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                "step {t}: {a} vs {b}"
            );
        }
    }
    // Bootstrap values are the critic on the observation after the last step.
    assert_eq!(
        c.bootstrap_values,
        policy.values(env.observations()).unwrap()
    );
    // The next chunk continues the sequence.
    let second = collect_rollout(env.as_mut(), &policy, &mut slots, 5).unwrap();
    assert_eq!(second.chunk.sequence, 1);
    // Its first observations are the ones the first chunk bootstrapped from.
    assert_eq!(
        second.chunk.values[..4],
        first.chunk.bootstrap_values[..],
        "V(s_T) of chunk 0 is V(s_0) of chunk 1"
    );
}

#[test]
fn episodes_match_the_env_records_and_the_chunk_rows() {
    let policy = policy(0, 2);
    let config = config(3, 0, 5);
    let collected = &rollouts(&config, &policy, &[400])[0];
    let c = &collected.chunk;
    assert!(!collected.episodes.is_empty());
    assert_eq!(collected.episodes.len(), collected.records.len());
    assert_eq!(
        collected.episodes.len(),
        c.dones.iter().filter(|&&d| d).count(),
        "one episode per done step"
    );
    let mut saw_truncated = false;
    for (episode, record) in collected.episodes.iter().zip(&collected.records) {
        let steps = episode.actions.len();
        assert_eq!(steps, record.length as usize);
        assert_eq!(episode.rewards.len(), steps);
        assert_eq!(episode.observations.len(), steps * 147);
        assert_eq!(episode.level_seed, record.level_seed);
        assert_eq!(episode.truncated, record.truncated);
        assert_eq!(episode.terminated, !record.truncated);
        let sum: f64 = episode.rewards.iter().map(|&r| f64::from(r)).sum();
        assert!((sum - record.episode_return).abs() < 1e-6);
        assert_eq!(episode.policy_version, 0);
        assert_eq!(episode.env_id, c.env_id);
        saw_truncated |= episode.truncated;
    }
    assert!(
        saw_truncated,
        "a random policy times out on some Empty-5x5 level"
    );
    // The first finished episode of slot 0 started at step 0: its rows are the chunk's.
    let e0 = collected
        .records
        .iter()
        .position(|r| r.env_index == 0)
        .expect("slot 0 finished an episode in 400 steps");
    let episode = &collected.episodes[e0];
    let steps = episode.actions.len();
    let obs = column(&c.observations, 3, 0, 147);
    let actions = column(&c.actions, 3, 0, 1);
    let rewards = column(&c.rewards, 3, 0, 1);
    let levels = column(&c.level_seeds, 3, 0, 1);
    assert_eq!(&episode.observations[..], &obs[..steps * 147]);
    assert_eq!(&episode.actions[..], &actions[..steps]);
    assert_eq!(episode.rewards, rewards[..steps]);
    assert!(levels[..steps].iter().all(|&l| l == episode.level_seed));
}

#[test]
fn episodes_carry_over_between_rollouts() {
    let policy = policy(0, 3);
    let config = config(2, 0, 9);
    let whole = &rollouts(&config, &policy, &[300])[0];
    let split = rollouts(&config, &policy, &[130, 170]);
    let joined: Vec<_> = split.iter().flat_map(|c| c.episodes.clone()).collect();
    assert_eq!(whole.episodes, joined);
    let columns = |c: &[&Collected]| -> Vec<u8> {
        c.iter()
            .flat_map(|c| c.chunk.observations.to_vec())
            .collect()
    };
    assert_eq!(columns(&[whole]), columns(&[&split[0], &split[1]]));
}

#[test]
fn same_seed_gives_identical_chunk_bytes_and_another_seed_does_not() {
    let policy = policy(1, 4);
    let bytes = |seed| {
        rollouts(&config(4, 0, seed), &policy, &[64, 64])
            .iter()
            .map(|c| c.chunk.encode_to_vec())
            .collect::<Vec<_>>()
    };
    let a = bytes(21);
    assert_eq!(a, bytes(21));
    assert_ne!(a, bytes(22));
}

#[test]
fn splitting_envs_across_actors_keeps_every_slots_stream() {
    let policy = policy(0, 5);
    let steps = [90, 60];
    let one = rollouts(&config(4, 0, 13), &policy, &steps);
    let low = rollouts(&config(2, 0, 13), &policy, &steps);
    let high = rollouts(&config(2, 2, 13), &policy, &steps);
    for (r, steps_r) in steps.iter().enumerate() {
        let whole = &one[r].chunk;
        for slot in 0..4 {
            let (part, e) = if slot < 2 {
                (&low[r].chunk, slot)
            } else {
                (&high[r].chunk, slot - 2)
            };
            assert_eq!(part.env_slots[e], slot as u32);
            let ctx = format!("rollout {r}, slot {slot}");
            assert_eq!(
                column(&whole.observations, 4, slot, 147),
                column(&part.observations, 2, e, 147),
                "{ctx}"
            );
            assert_eq!(
                column(&whole.actions, 4, slot, 1),
                column(&part.actions, 2, e, 1),
                "{ctx}"
            );
            assert_eq!(
                column(&whole.log_probs, 4, slot, 1),
                column(&part.log_probs, 2, e, 1),
                "{ctx}"
            );
            assert_eq!(
                column(&whole.values, 4, slot, 1),
                column(&part.values, 2, e, 1),
                "{ctx}"
            );
            assert_eq!(
                column(&whole.rewards, 4, slot, 1),
                column(&part.rewards, 2, e, 1),
                "{ctx}"
            );
            assert_eq!(
                column(&whole.level_seeds, 4, slot, 1),
                column(&part.level_seeds, 2, e, 1),
                "{ctx}"
            );
            assert_eq!(
                whole.bootstrap_values[slot], part.bootstrap_values[e],
                "{ctx}"
            );
            assert_eq!(column(&whole.actions, 4, slot, 1).len(), *steps_r);
        }
    }
}

#[test]
fn policy_for_other_envs_is_refused() {
    let spec = ModelSpec::MinigridMlp {
        obs_len: 147,
        hidden: 8,
        num_actions: 5,
    };
    let params = Params::init(&spec, &mut Pcg64::seed_from_u64(0), &Device::Cpu).unwrap();
    let bytes = encode_weights(&spec, 0, &params.tensor_map()).unwrap();
    let wrong = Policy::from_safetensors(0, &bytes).unwrap();
    let (mut env, mut slots) = actor(&config(2, 0, 0));
    let error = collect_rollout(env.as_mut(), &wrong, &mut slots, 4).unwrap_err();
    assert!(error.to_string().contains("5 actions"), "{error}");
    // The version inside the bytes must be the published one.
    assert!(Policy::from_safetensors(1, &bytes).is_err());
}

#[test]
fn evaluator_plays_test_levels_only_and_is_reproducible() {
    let policy = policy(7, 6);
    let mut config = config(3, 0, 17);
    config.role = Role::Evaluator {
        test_levels: SeedRange::new(1_000, 20).unwrap(),
        episodes_per_slot: 2,
        max_evaluations: Some(1),
    };
    config.validate().unwrap();
    // As the evaluator role plays every version: 2 episodes per slot, spread over the test
    // levels, 3 at a time.
    let run = || {
        let levels = spread_levels(config.levels(), 2 * 3);
        let results = evaluate_levels(&policy, &levels, 3, 17, ActionChoice::Sampled, |level| {
            build_level_env(&config, level)
        })
        .unwrap();
        Evaluation::of(policy.version(), &results)
    };
    let evaluation = run();
    assert_eq!(evaluation.policy_version, 7);
    assert_eq!(evaluation.episodes, 6);
    assert_eq!(evaluation.levels.len(), 6);
    assert!(evaluation.levels.iter().all(|l| (1_000..1_020).contains(l)));
    assert!((0.0..=1.0).contains(&evaluation.success_rate));
    assert!(evaluation.mean_length >= 1.0 && evaluation.mean_length <= 100.0);
    assert_eq!(evaluation, run());
    // Test levels overlapping the training levels are refused.
    config.role = Role::Evaluator {
        test_levels: SeedRange::new(40, 20).unwrap(),
        episodes_per_slot: 2,
        max_evaluations: None,
    };
    assert!(config.validate().is_err());
}

#[test]
fn procgen_chunks_have_frame_shapes_and_repeat_per_seed() {
    // The real game through procgen's libenv.so (from .venv or HEADSTART_PROCGEN_LIB).
    let spec = ModelSpec::procgen();
    let params = Params::init(&spec, &mut Pcg64::seed_from_u64(8), &Device::Cpu).unwrap();
    let bytes = encode_weights(&spec, 2, &params.tensor_map()).unwrap();
    let policy = Policy::from_safetensors(2, &bytes).unwrap();
    let mut config = ActorConfig::rollout("grpc://127.0.0.1:1", "procgen:ninja", 2, 1, 4);
    config.train_levels = SeedRange::new(0, 200).unwrap();
    let chunk = || rollouts(&config, &policy, &[6]).remove(0).chunk;
    let c = chunk();
    assert_eq!(c.env_id, "procgen:ninja");
    assert_eq!(c.env_slots, vec![2, 3]);
    assert_eq!(c.obs_spec.as_ref().unwrap().shape, vec![64, 64, 3]);
    assert_eq!(c.observations.len(), 6 * 2 * 64 * 64 * 3);
    assert!(c.actions.iter().all(|&a| a < 15));
    assert!(c.level_seeds.iter().all(|&s| s < 200));
    assert_eq!(c.bootstrap_values.len(), 2);
    assert_eq!(c.encode_to_vec(), chunk().encode_to_vec());
}
