//! Every input libenv would `exit()` or misbehave on is rejected in Rust with a typed error,
//! and the process goes on: each test ends by stepping a real env after the rejections.

mod procgen_support;

use headstart_envs::procgen::{
    DistributionMode, Game, LibenvHandle, LibraryLocation, ProcgenError, ProcgenLibrary,
    ProcgenOptions, ProcgenVecEnv,
};
use headstart_envs::{EnvError, VecEnv};
use procgen_support::library;

/// Proof of survival: a real env still works in this process.
fn still_alive() {
    let mut env =
        ProcgenVecEnv::from_task("procgen:ninja", 2).expect("a valid env after the rejections");
    env.step(&[4, 7])
        .expect("a valid step after the rejections");
    assert_eq!(env.observations().len(), 2 * 64 * 64 * 3);
}

fn rejected_option(options: ProcgenOptions) -> ProcgenError {
    match LibenvHandle::with_library(library(), options.clone()) {
        Ok(_) => panic!("{options:?} was accepted"),
        Err(error) => error,
    }
}

#[test]
fn procgen_unknown_games_and_task_ids_are_rejected() {
    for task in [
        "procgen:nonsense",
        "procgen:",
        "procgen:coinrun_old",
        "procgen:Ninja",
    ] {
        match ProcgenVecEnv::from_task(task, 1) {
            Err(EnvError::Procgen(ProcgenError::UnknownGame(name))) => {
                assert_eq!(Some(name.as_str()), task.strip_prefix("procgen:"))
            }
            other => panic!("{task}: expected UnknownGame, got {:?}", other.err()),
        }
    }
    for task in ["ninja", "minigrid:ninja", ""] {
        assert!(matches!(
            ProcgenVecEnv::from_task(task, 1),
            Err(EnvError::Procgen(ProcgenError::NotAProcgenTask(_)))
        ));
    }
    still_alive();
}

#[test]
fn procgen_modes_a_game_does_not_support_are_rejected() {
    let cases = [
        (Game::Ninja, DistributionMode::Extreme),
        (Game::Ninja, DistributionMode::Memory),
        (Game::Climber, DistributionMode::Extreme),
        (Game::Climber, DistributionMode::Memory),
        (Game::Starpilot, DistributionMode::Memory),
        (Game::Maze, DistributionMode::Extreme),
    ];
    for (game, mode) in cases {
        let options = ProcgenOptions {
            distribution_mode: mode,
            ..ProcgenOptions::new(game, 1)
        };
        match rejected_option(options) {
            ProcgenError::UnsupportedMode {
                game: g, mode: m, ..
            } => assert_eq!((g, m), (game, mode)),
            other => panic!("{game} {mode}: expected UnsupportedMode, got {other}"),
        }
    }
    still_alive();
}

#[test]
fn procgen_out_of_range_options_are_rejected() {
    let base = ProcgenOptions::new(Game::Climber, 2);
    let cases = [
        (
            "num_envs",
            ProcgenOptions {
                num_envs: 0,
                ..base.clone()
            },
        ),
        (
            "num_envs",
            ProcgenOptions {
                num_envs: 1 << 20,
                ..base.clone()
            },
        ),
        (
            "num_threads",
            ProcgenOptions {
                num_threads: 10_000,
                ..base.clone()
            },
        ),
        (
            "start_level",
            ProcgenOptions {
                start_level: u32::MAX,
                ..base.clone()
            },
        ),
        (
            "num_levels",
            ProcgenOptions {
                num_levels: 1 << 31,
                ..base.clone()
            },
        ),
        (
            "num_levels",
            ProcgenOptions {
                start_level: 2_000_000_000,
                num_levels: 200_000_000,
                ..base.clone()
            },
        ),
        (
            "rand_seed",
            ProcgenOptions {
                rand_seed: 1 << 31,
                ..base.clone()
            },
        ),
    ];
    for (name, options) in cases {
        match rejected_option(options) {
            ProcgenError::InvalidOption { name: got, .. } => assert_eq!(got, name),
            other => panic!("expected InvalidOption {name}, got {other}"),
        }
    }
    still_alive();
}

#[test]
fn procgen_bad_actions_are_rejected_and_change_nothing() {
    let mut env = ProcgenVecEnv::from_task("procgen:climber", 3).unwrap();
    env.step(&[7, 7, 7]).unwrap();
    let before = env.observations().to_vec();
    for (actions, slot, action) in [
        ([15u8, 0, 0], 0, 15u8),
        ([0, 0, 255], 2, 255),
        ([4, 14, 16], 2, 16),
    ] {
        match env.step(&actions) {
            Err(EnvError::ActionOutOfRange {
                env_index,
                action: got,
                num_actions: 15,
            }) => {
                assert_eq!((env_index, got), (slot, action))
            }
            other => panic!("{actions:?}: expected ActionOutOfRange, got {other:?}"),
        }
        assert_eq!(
            env.observations(),
            &before[..],
            "a rejected batch must not step anything"
        );
    }
    for actions in [&[][..], &[1, 2][..], &[1, 2, 3, 4][..]] {
        assert!(
            matches!(env.step(actions), Err(EnvError::WrongActionCount { expected: 3, got }) if got == actions.len())
        );
    }
    assert_eq!(env.observations(), &before[..]);
    env.step(&[14, 0, 8])
        .expect("the env still steps after rejections");
    still_alive();
}

#[test]
fn procgen_a_second_library_path_is_rejected() {
    let loaded = library();
    let mut elsewhere = loaded.location().clone();
    elsewhere.library = "/tmp/elsewhere/procgen/data/prebuilt/libenv.so".into();
    assert!(matches!(
        ProcgenLibrary::load(elsewhere),
        Err(ProcgenError::AlreadyLoaded { .. })
    ));
    // The same path again is the already-loaded library, not a second copy.
    let again = ProcgenLibrary::load(loaded.location().clone()).unwrap();
    assert!(std::ptr::eq(again, loaded));
    still_alive();
}

/// Runs before anything loads libenv in this test process (nextest: one process per test).
#[test]
fn procgen_a_shared_library_that_is_not_libenv_is_rejected() {
    let real = LibraryLocation::discover().expect("procgen installed (run scripts/setup.sh)");
    let not_libenv = [
        "/lib/x86_64-linux-gnu/libm.so.6",
        "/usr/lib/x86_64-linux-gnu/libm.so.6",
    ]
    .into_iter()
    .find(|path| std::path::Path::new(path).exists())
    .expect("libm present on a Debian machine");
    let fake = LibraryLocation {
        library: not_libenv.into(),
        resource_root: real.resource_root.clone(),
    };
    match ProcgenLibrary::load(fake) {
        Err(ProcgenError::MissingSymbol { symbol, .. }) => assert_eq!(symbol, "libenv_version"),
        Err(other) => panic!("expected MissingSymbol, got {other}"),
        Ok(_) => panic!("libm was accepted as libenv"),
    }
    let missing = LibraryLocation {
        library: "/nonexistent/libenv.so".into(),
        resource_root: real.resource_root.clone(),
    };
    assert!(matches!(
        ProcgenLibrary::load(missing),
        Err(ProcgenError::Load { .. })
    ));
    ProcgenLibrary::load(real).expect("the real library still loads");
    still_alive();
}
