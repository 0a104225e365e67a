//! Frame-exact equality with procgen's own gym3 env in Python for the same options, levels
//! and actions: every frame hash, reward, `first` flag and info field, step by step.

mod procgen_support;

use headstart_envs::procgen::{DistributionMode, Game, ProcgenOptions};
use procgen_support::{Run, assert_same_records, episode_ends, run_python, run_rust};

/// The paper's setting: 200 training levels, easy mode; long enough for several episodes.
fn benchmark_run(game: Game, rand_seed: u32, steps: usize) -> Run {
    let options = ProcgenOptions {
        num_levels: 200,
        start_level: 0,
        rand_seed,
        ..ProcgenOptions::new(game, 4)
    };
    Run::random(&options, steps, u64::from(rand_seed) + 1000)
}

fn assert_matches_python(run: Run, min_episode_ends: usize) {
    let python = run_python(std::slice::from_ref(&run));
    let rust = run_rust(0, &run, run.num_threads);
    assert_same_records(&rust, &python, &run.game);
    let ends = episode_ends(&rust);
    assert!(
        ends >= min_episode_ends,
        "{}: only {ends} episode ends; the run did not cover resets",
        run.game
    );
}

#[test]
fn procgen_ninja_matches_python_frame_for_frame() {
    let run = benchmark_run(Game::Ninja, 11, 1500);
    assert_matches_python(run.clone(), 4);
    // Negative control: the comparison notices a different level stream.
    let other_seed = Run {
        rand_seed: run.rand_seed + 1,
        ..run.clone()
    };
    let python = run_python(std::slice::from_ref(&run));
    assert_ne!(
        run_rust(0, &other_seed, 0),
        python,
        "a different rand_seed must change the records"
    );
}

#[test]
fn procgen_climber_matches_python_frame_for_frame() {
    assert_matches_python(benchmark_run(Game::Climber, 12, 1500), 4);
}

#[test]
fn procgen_coinrun_matches_python_frame_for_frame() {
    assert_matches_python(benchmark_run(Game::Coinrun, 13, 1000), 4);
}

/// Hard mode, unlimited levels, no backgrounds, camera not centred, and libenv worker
/// threads on the Rust side against inline stepping in Python.
#[test]
fn procgen_ninja_hard_mode_and_other_options_match_python() {
    let options = ProcgenOptions {
        num_levels: 0,
        start_level: 0,
        distribution_mode: DistributionMode::Hard,
        rand_seed: 99,
        center_agent: false,
        use_backgrounds: false,
        ..ProcgenOptions::new(Game::Ninja, 3)
    };
    let run = Run::random(&options, 600, 5);
    let python = run_python(std::slice::from_ref(&run));
    let rust = run_rust(0, &run, 2);
    assert_same_records(&rust, &python, "ninja hard");
}

/// Every game in every mode it supports, short runs, one Python process.
#[test]
fn procgen_all_sixteen_games_in_every_mode_match_python() {
    let mut runs = Vec::new();
    for game in Game::ALL {
        for mode in game.supported_modes() {
            let options = ProcgenOptions {
                num_levels: 50,
                start_level: 1000,
                distribution_mode: mode,
                rand_seed: runs.len() as u32,
                ..ProcgenOptions::new(game, 2)
            };
            runs.push(Run::random(&options, 120, runs.len() as u64));
        }
    }
    assert_eq!(runs.len(), 16 * 2 + 4 + 6);
    let python = run_python(&runs);
    let rust: Vec<_> = runs
        .iter()
        .enumerate()
        .flat_map(|(i, run)| run_rust(i, run, 0))
        .collect();
    assert_same_records(&rust, &python, "all games");
}
