//! The fixed-level evaluation core (`evaluate_levels`, what `headstart eval` and the BC-only
//! evaluation run) against real MiniGrid envs with fixed weights: every episode on its own
//! level, results in episode order, reproducible, the same however many run at once, and
//! greedy actions deterministic per level.

use candle_core::Device;
use headstart_actor::{
    ActionChoice, ActorConfig, Evaluation, Policy, build_level_env, episode_level, evaluate_levels,
    spread_levels,
};
use headstart_envs::minigrid::SeedRange;
use headstart_policy::{ModelSpec, Params, encode_weights};
use rand::SeedableRng;
use rand_pcg::Pcg64;

fn policy(init_seed: u64) -> Policy {
    let spec = ModelSpec::minigrid();
    let params = Params::init(&spec, &mut Pcg64::seed_from_u64(init_seed), &Device::Cpu).unwrap();
    let bytes = encode_weights(&spec, 3, &params.tensor_map()).unwrap();
    Policy::from_safetensors(3, &bytes).unwrap()
}

fn config() -> ActorConfig {
    ActorConfig::rollout("grpc://127.0.0.1:1", "MiniGrid-Empty-5x5-v0", 4, 0, 0)
}

#[test]
fn levels_spread_over_the_range_and_a_level_env_stays_on_its_level() {
    let range = SeedRange::new(10, 4).unwrap();
    assert_eq!(spread_levels(range, 6), [10, 11, 12, 13, 10, 11]);
    assert_eq!(episode_level(range, 9), 11);
    let mut env = build_level_env(&config(), 7).unwrap();
    assert_eq!(env.num_envs(), 1);
    env.reset().unwrap();
    let mut finished = 0;
    while finished < 3 {
        assert_eq!(env.level_seeds(), [7]);
        env.step(&[2]).unwrap();
        for record in env.finished_episodes() {
            assert_eq!(record.level_seed, 7);
            finished += 1;
        }
    }
}

#[test]
fn fixed_level_evaluation_is_reproducible_and_independent_of_parallelism() {
    let policy = policy(5);
    let config = config();
    let levels = spread_levels(SeedRange::new(100, 5).unwrap(), 12);
    let run = |parallel, seed, choice| {
        evaluate_levels(&policy, &levels, parallel, seed, choice, |level| {
            build_level_env(&config, level)
        })
        .unwrap()
    };
    let one = run(1, 9, ActionChoice::Sampled);
    assert_eq!(one.len(), 12);
    let played: Vec<u64> = one.iter().map(|e| e.level).collect();
    assert_eq!(played, levels);
    assert!(one.iter().all(|e| (1..=100).contains(&e.length)));
    assert_eq!(run(1, 9, ActionChoice::Sampled), one);
    assert_eq!(run(4, 9, ActionChoice::Sampled), one);
    assert_eq!(run(16, 9, ActionChoice::Sampled), one);
    assert_ne!(
        run(4, 10, ActionChoice::Sampled),
        one,
        "another seed, other actions"
    );
    let summary = Evaluation::of(3, &one);
    assert_eq!(summary.episodes, 12);
    assert_eq!(summary.levels, levels);
    assert!((0.0..=1.0).contains(&summary.success_rate));
    // Greedy: the seed does not matter and a level's episodes are all the same episode.
    let greedy = run(3, 0, ActionChoice::Greedy);
    assert_eq!(run(5, 1, ActionChoice::Greedy), greedy);
    for (i, episode) in greedy.iter().enumerate().skip(5) {
        assert_eq!(*episode, greedy[i - 5]);
    }
    // No episodes, or none at a time, is a config error.
    assert!(
        evaluate_levels(&policy, &[], 4, 0, ActionChoice::Sampled, |level| {
            build_level_env(&config, level)
        })
        .is_err()
    );
    assert!(
        evaluate_levels(&policy, &levels, 0, 0, ActionChoice::Sampled, |level| {
            build_level_env(&config, level)
        })
        .is_err()
    );
}
