//! The bookkeeping `ProcgenVecEnv` adds on top of libenv: episode returns and lengths,
//! success from `prev_level_complete`, time-outs told apart from deaths, level seeds, reset.

mod procgen_support;

use headstart_envs::VecEnv;
use headstart_envs::procgen::{
    DistributionMode, Game, LibenvHandle, ProcgenOptions, ProcgenVecEnv,
};
use procgen_support::{Run, library};

/// The limits in game.cpp and the games' constructors, read back from each game's own
/// serialized state. (docs/PROCGEN.md lists jumper as 2000: that is its memory-mode limit;
/// procgen's Python env, stepped with no-ops, ends jumper episodes at 1000 easy, 2000 memory.)
#[test]
fn procgen_time_limits_are_read_from_the_games() {
    let expected = |game: Game| match game {
        Game::Bigfish => 6000,
        Game::Bossfight | Game::Plunder => 4000,
        Game::Leaper | Game::Maze => 500,
        _ => 1000,
    };
    for game in Game::ALL {
        let handle = LibenvHandle::with_library(library(), ProcgenOptions::new(game, 1)).unwrap();
        assert_eq!(handle.timeout(), expected(game), "{game}");
    }
    // A mode-dependent limit (set in jumper's game_reset for memory mode).
    let memory = ProcgenOptions {
        distribution_mode: DistributionMode::Memory,
        ..ProcgenOptions::new(Game::Jumper, 1)
    };
    assert_eq!(
        LibenvHandle::with_library(library(), memory)
            .unwrap()
            .timeout(),
        2000
    );
}

/// Ninja standing still (no-op action 4) neither dies nor wins, so every episode is a
/// time-out at exactly 1000 steps.
#[test]
fn procgen_a_time_out_is_truncation_at_exactly_the_limit() {
    let options = ProcgenOptions {
        num_levels: 200,
        rand_seed: 5,
        ..ProcgenOptions::new(Game::Ninja, 2)
    };
    let mut env = ProcgenVecEnv::new(options).unwrap();
    assert_eq!(env.timeout(), 1000);
    let start_seeds = env.level_seeds().to_vec();
    for step in 1..=999 {
        env.step(&[4, 4]).unwrap();
        assert!(
            env.finished_episodes().is_empty(),
            "episode ended early at step {step}"
        );
    }
    let frame_before_limit = env.observations()[..64 * 64 * 3].to_vec();
    env.step(&[4, 4]).unwrap();
    assert_eq!(env.truncated(), &[true, true]);
    assert_eq!(env.terminated(), &[false, false]);
    let finished = env.finished_episodes();
    assert_eq!(finished.len(), 2);
    for (slot, record) in finished.iter().enumerate() {
        assert_eq!(record.env_index, slot);
        assert_eq!(record.length, 1000);
        assert!(record.truncated && !record.success);
        assert_eq!(record.episode_return, 0.0);
        assert_eq!(record.level_seed, start_seeds[slot]);
    }
    assert_eq!(env.final_observation(0), &frame_before_limit[..]);
    env.step(&[4, 4]).unwrap();
    assert!(env.finished_episodes().is_empty());
    assert_eq!(env.truncated(), &[false, false]);
}

/// Random play: records agree with the raw per-step stream, and deaths and wins are
/// terminations, not truncations.
#[test]
fn procgen_episode_records_agree_with_the_raw_step_stream() {
    for game in [Game::Ninja, Game::Climber] {
        let options = ProcgenOptions {
            num_levels: 200,
            rand_seed: 21,
            ..ProcgenOptions::new(game, 4)
        };
        let run = Run::random(&options, 2500, 9);
        let mut env = ProcgenVecEnv::new(options).unwrap();
        let mut returns = [0.0f64; 4];
        let mut lengths = [0u32; 4];
        let (mut episodes, mut successes, mut truncations) = (0, 0, 0);
        for actions in &run.actions {
            env.step(actions).unwrap();
            let raw = env.handle();
            let mut expected = Vec::new();
            for slot in 0..4 {
                returns[slot] += f64::from(raw.rewards()[slot]);
                lengths[slot] += 1;
                assert_eq!(env.rewards()[slot], raw.rewards()[slot]);
                assert_eq!(env.level_seeds()[slot], raw.level_seeds()[slot] as u64);
                let ended = raw.first()[slot] == 1;
                assert_eq!(env.terminated()[slot] || env.truncated()[slot], ended);
                assert!(!(env.terminated()[slot] && env.truncated()[slot]));
                if ended {
                    let success = raw.prev_level_complete()[slot] == 1;
                    expected.push((
                        slot,
                        returns[slot],
                        lengths[slot],
                        success,
                        raw.prev_level_seeds()[slot] as u64,
                    ));
                    assert_eq!(
                        env.truncated()[slot],
                        !success && lengths[slot] == 1000,
                        "{game} slot {slot}"
                    );
                    returns[slot] = 0.0;
                    lengths[slot] = 0;
                }
            }
            let got: Vec<_> = env
                .finished_episodes()
                .iter()
                .map(|r| {
                    (
                        r.env_index,
                        r.episode_return,
                        r.length,
                        r.success,
                        r.level_seed,
                    )
                })
                .collect();
            assert_eq!(got, expected, "{game}");
            for record in env.finished_episodes() {
                episodes += 1;
                successes += usize::from(record.success);
                truncations += usize::from(record.truncated);
                assert!(record.level_seed < 200);
                // Ninja pays 10 only for a win; Climber's win adds 10 to the star rewards.
                if record.success {
                    assert!(
                        record.episode_return >= 10.0,
                        "{game}: a win returned {}",
                        record.episode_return
                    );
                } else if game == Game::Ninja {
                    assert_eq!(record.episode_return, 0.0);
                }
            }
        }
        assert!(episodes >= 8, "{game}: only {episodes} episodes");
        assert!(
            successes >= 1,
            "{game}: no level solved in {episodes} random episodes"
        );
        assert!(truncations < episodes, "{game}: every episode timed out");
    }
}

#[test]
fn procgen_reset_starts_new_levels_only_after_steps() {
    let options = ProcgenOptions {
        num_levels: 0,
        rand_seed: 8,
        ..ProcgenOptions::new(Game::Climber, 3)
    };
    let mut env = ProcgenVecEnv::new(options).unwrap();
    let initial_frames = env.observations().to_vec();
    let initial_seeds = env.level_seeds().to_vec();
    env.reset().unwrap();
    assert_eq!(
        env.observations(),
        &initial_frames[..],
        "a reset right after creation must not use up a level"
    );
    assert_eq!(env.level_seeds(), &initial_seeds[..]);
    for _ in 0..10 {
        env.step(&[7, 5, 1]).unwrap();
    }
    env.reset().unwrap();
    assert_ne!(
        env.level_seeds(),
        &initial_seeds[..],
        "reset after steps starts new levels"
    );
    assert!(
        env.finished_episodes().is_empty(),
        "aborted episodes are not reported"
    );
    assert_eq!(env.rewards(), &[0.0, 0.0, 0.0]);
    // Episode lengths restart: the next time-out comes a full limit after the reset.
    env.step(&[4, 4, 4]).unwrap();
    assert!(env.finished_episodes().iter().all(|r| r.length == 1));
}
