//! The same options and actions give the same frames, rewards and flags: across handles in
//! one process, across libenv worker-thread counts, and across concurrently used handles.

mod procgen_support;

use headstart_envs::procgen::{Game, ProcgenOptions};
use procgen_support::{Run, episode_ends, run_rust};

fn ninja_and_climber_runs() -> Vec<Run> {
    [Game::Ninja, Game::Climber]
        .into_iter()
        .map(|game| {
            let options = ProcgenOptions {
                num_levels: 200,
                rand_seed: 3,
                ..ProcgenOptions::new(game, 4)
            };
            Run::random(&options, 1200, 77)
        })
        .collect()
}

#[test]
fn procgen_same_options_and_actions_give_identical_streams_for_any_thread_count() {
    for (index, run) in ninja_and_climber_runs().iter().enumerate() {
        let inline = run_rust(index, run, 0);
        assert!(
            episode_ends(&inline) >= 2,
            "{}: too few episode ends to test resets",
            run.game
        );
        assert_eq!(
            inline,
            run_rust(index, run, 0),
            "{}: two inline runs differ",
            run.game
        );
        for threads in [1, 3] {
            assert_eq!(
                inline,
                run_rust(index, run, threads),
                "{}: {threads} libenv threads differ",
                run.game
            );
        }
    }
}

#[test]
fn procgen_handles_on_separate_threads_match_sequential_runs() {
    let runs = ninja_and_climber_runs();
    let sequential: Vec<_> = runs
        .iter()
        .enumerate()
        .map(|(i, run)| run_rust(i, run, 0))
        .collect();
    let concurrent: Vec<_> = std::thread::scope(|scope| {
        let workers: Vec<_> = runs
            .iter()
            .enumerate()
            .map(|(i, run)| scope.spawn(move || run_rust(i, run, 0)))
            .collect();
        workers
            .into_iter()
            .map(|worker| worker.join().unwrap())
            .collect()
    });
    assert_eq!(sequential, concurrent);
}

#[test]
fn procgen_different_rand_seeds_give_different_levels() {
    let run = &ninja_and_climber_runs()[0];
    let other = Run {
        rand_seed: run.rand_seed + 1,
        ..run.clone()
    };
    let a = run_rust(0, run, 0);
    let b = run_rust(0, &other, 0);
    assert_ne!(
        a[0].level_seed, b[0].level_seed,
        "rand_seed must pick the level streams"
    );
}
