//! The installed library is the pinned one and is found the way the docs say.

mod procgen_support;

use headstart_envs::procgen::LibraryLocation;
use sha2::{Digest, Sha256};

/// sha256 of `procgen/data/prebuilt/libenv.so` in procgen-mirror 0.10.7 (docs/PROCGEN.md §6).
const PINNED_LIBENV_SHA256: &str =
    "4ce4e3d8e4dcae5a112bfcd6f8ee910ab7a2183a1230f0cbec38502fb5e1b0e2";

#[test]
fn procgen_the_discovered_library_is_the_pinned_build() {
    let location = LibraryLocation::discover()
        .unwrap_or_else(|error| panic!("{error} (run scripts/setup.sh)"));
    assert!(
        location
            .library
            .ends_with("procgen/data/prebuilt/libenv.so"),
        "{location:?}"
    );
    assert!(
        location.resource_root.ends_with("/procgen/data/assets/"),
        "{location:?}"
    );
    let bytes = std::fs::read(&location.library).unwrap();
    assert_eq!(hex::encode(Sha256::digest(&bytes)), PINNED_LIBENV_SHA256);
    // The process-wide library is the one loaded from that location.
    let library = procgen_support::library();
    assert_eq!(library.location(), &location);
}

/// Frames are stable across processes and runs: these hashes were printed by procgen's own
/// Python env (`scripts/python/procgen_reference.py replay --game ninja --seed 5 --actions
/// 7,7,5,8`) in a separate process when this test was written.
#[test]
fn procgen_ninja_level_5_renders_the_recorded_frames() {
    use headstart_envs::procgen::{Game, LibenvHandle, ProcgenOptions};
    let options = ProcgenOptions {
        num_levels: 1,
        start_level: 5,
        ..ProcgenOptions::new(Game::Ninja, 1)
    };
    let mut handle = LibenvHandle::with_library(procgen_support::library(), options).unwrap();
    let mut hashes = vec![procgen_support::frame_sha256(handle.observations())];
    for action in [7, 7, 5, 8] {
        handle.step(&[action]).unwrap();
        hashes.push(procgen_support::frame_sha256(handle.observations()));
    }
    assert_eq!(
        hashes,
        [
            "2602f81fa082cb39d1d2ba56b73dfaed02559187adea33dfddc5feedcfce2103",
            "814a805196a161399a3fcb3f9b1a11413f527e7a8a51c970f50e1bb052b6365e",
            "045b13c2111d4e6bef1bec137b24d4fe0483a3281f9c669bf54f16b88e36eeb2",
            "e6582a121be6cb81279d24fee9ac2a3cc32031bb9ae3a04f7b27ab9f2864c846",
            "eb996ffa7a83b8d49a72eef1e6dab50390540422675afd4c8a085aa8b665072b",
        ]
    );
}
