//! The installed library is the pinned one and is found the way the docs say.

mod procgen_support;

use headstart_envs::procgen::LibraryLocation;
use sha2::{Digest, Sha256};

/// sha256 of `procgen/data/prebuilt/libenv.so` in procgen-mirror 0.10.7 (spec/procgen.md §6).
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
