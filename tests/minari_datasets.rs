//! Minari datasets in and out (`demos import-minari`, `demos export --format minari`) with
//! the real `minari` package as the peer on both sides (scripts/python/minari_datasets.py,
//! run through `HEADSTART_PYTHON`): minari's own `DataCollector` writes what headstart
//! imports and replays, and `minari.load_dataset` reads what headstart exports, checked
//! value for value and replayed in minigrid itself. 34 s of CPU for the four tests (95 s
//! wall on the 2-core machine at load 20), most of it Python importing minari and jax.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::EXE;
use serde_json::Value;

/// `headstart ARGS` with `MINARI_DATASETS_PATH=root`.
fn headstart(root: &Path, args: &[&str]) -> Output {
    Command::new(EXE)
        .args(args)
        .env("MINARI_DATASETS_PATH", root)
        .env("HEADSTART_PYTHON", common::python())
        .output()
        .unwrap()
}

/// `headstart demos export FILE --format minari --out OUT`, datasets under `root`.
fn export_minari(root: &Path, file: &Path, out: &Path) -> Output {
    headstart(
        root,
        &[
            "demos",
            "export",
            file.to_str().unwrap(),
            "--format",
            "minari",
            "--out",
            out.to_str().unwrap(),
        ],
    )
}

/// The one JSON line a successful command prints.
fn json_of(output: &Output) -> Value {
    assert!(
        output.status.success(),
        "failed ({}):\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

/// scripts/python/minari_datasets.py COMMAND ROOT ID ARGS.
fn peer(command: &str, root: &Path, id: &str, args: &[&str]) -> Value {
    let script = common::workspace().join("scripts/python/minari_datasets.py");
    let output = Command::new(common::python())
        .arg(script)
        .args([command, root.to_str().unwrap(), id])
        .args(args)
        .output()
        .unwrap();
    json_of(&output)
}

/// `demos verify --json` passes and names exactly these levels.
fn assert_replays(root: &Path, file: &Path, seeds: &[u64]) {
    let report = json_of(&headstart(
        root,
        &["demos", "verify", file.to_str().unwrap(), "--json"],
    ));
    assert_eq!(report["ok"], true, "{report}");
    let levels: Vec<u64> = report["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["level_seed"].as_u64().unwrap())
        .collect();
    assert_eq!(levels, seeds);
}

#[test]
fn datasets_minari_collected_import_and_replay() {
    let dir = common::scratch("collected");
    let root = dir.join("minari");
    // DataCollector around ImgObsWrapper(minigrid), a seeded random walk, reset(seed=10+i).
    let collected = peer(
        "collect",
        &root,
        "tests/empty/random-v0",
        &[
            "--env",
            "MiniGrid-Empty-5x5-v0",
            "--episodes",
            "6",
            "--seed",
            "10",
        ],
    );
    // Both ends occur, so termination and truncation are both mapped.
    assert!(collected["terminated"].as_u64().unwrap() > 0, "{collected}");
    assert!(collected["truncated"].as_u64().unwrap() > 0, "{collected}");
    let file = dir.join("random.safetensors");
    // By id, under MINARI_DATASETS_PATH.
    let imported = json_of(&headstart(
        &root,
        &[
            "demos",
            "import-minari",
            "tests/empty/random-v0",
            "--out",
            file.to_str().unwrap(),
        ],
    ));
    assert_eq!(imported["episodes"], 6, "{imported}");
    assert_eq!(imported["steps"], collected["steps"], "{imported}");
    assert_eq!(imported["env_id"], "MiniGrid-Empty-5x5-v0");
    assert_eq!(imported["rng_backend"], "numpy");
    assert_replays(&root, &file, &[10, 11, 12, 13, 14, 15]);

    // 64-bit seeds (what DataCollector's autoseed draws for an unseeded reset) are levels too.
    let big = u64::MAX - 9;
    let auto = peer(
        "collect",
        &root,
        "tests/empty/bigseed-v0",
        &[
            "--env",
            "MiniGrid-Empty-5x5-v0",
            "--episodes",
            "3",
            "--seed",
            &big.to_string(),
        ],
    );
    assert_eq!(auto["seeds"][2], big + 2, "{auto}");
    let big_file = dir.join("bigseed.safetensors");
    json_of(&headstart(
        &root,
        &[
            "demos",
            "import-minari",
            "tests/empty/bigseed-v0",
            "--out",
            big_file.to_str().unwrap(),
        ],
    ));
    assert_replays(&root, &big_file, &[big, big + 1, big + 2]);

    // Dict observations (image, direction, mission), by path, on a task with a door and a key.
    let dict = peer(
        "dict",
        &root,
        "tests/doorkey/dict-v0",
        &[
            "--env",
            "MiniGrid-DoorKey-5x5-v0",
            "--episodes",
            "3",
            "--seed",
            "40",
        ],
    );
    let dict_file = dir.join("dict.safetensors");
    let imported = json_of(&headstart(
        &root,
        &[
            "demos",
            "import-minari",
            root.join("tests/doorkey/dict-v0").to_str().unwrap(),
            "--out",
            dict_file.to_str().unwrap(),
        ],
    ));
    assert_eq!(imported["steps"], dict["steps"], "{imported}");
    assert_replays(&root, &dict_file, &[40, 41, 42]);
}

#[test]
fn datasets_minari_exports_load_in_minari() {
    let dir = common::scratch("exported");
    let root = dir.join("minari");
    let bot = common::workspace().join("data/O1Dlhb_bot.safetensors");
    let out = root.join("headstart/O1Dlhb-bot-v0");
    let exported = json_of(&export_minari(&root, &bot, &out));
    assert_eq!(exported["dataset_id"], "headstart/O1Dlhb-bot-v0");
    assert_eq!(exported["episodes"], 64, "{exported}");
    let loaded = peer(
        "check-export",
        &root,
        "headstart/O1Dlhb-bot-v0",
        &["--source", bot.to_str().unwrap()],
    );
    assert_eq!(loaded["episodes"], 64, "{loaded}");
    assert_eq!(loaded["steps"], exported["steps"], "{loaded}");
    assert_eq!(loaded["terminated"], 64, "{loaded}");

    // The paper's action numbering and episodes the time limit cut: actions renumbered,
    // truncations marked; then back in, and it still replays.
    let random = dir.join("random.safetensors");
    json_of(&headstart(
        &root,
        &[
            "demos",
            "generate",
            "--task",
            "MiniGrid-DoorKey-5x5-v0",
            "--policy",
            "random",
            "--episodes",
            "3",
            "--levels",
            "7..10",
            "--action-order",
            "paper",
            "--out",
            random.to_str().unwrap(),
        ],
    ));
    let out = root.join("headstart/DoorKey-random-v0");
    let out_str = out.to_str().unwrap();
    json_of(&export_minari(&root, &random, &out));
    let loaded = peer(
        "check-export",
        &root,
        "headstart/DoorKey-random-v0",
        &["--source", random.to_str().unwrap()],
    );
    assert_eq!(loaded["truncated"], 3, "{loaded}");
    let back = dir.join("back.safetensors");
    json_of(&headstart(
        &root,
        &[
            "demos",
            "import-minari",
            out_str,
            "--out",
            back.to_str().unwrap(),
        ],
    ));
    assert_replays(&root, &back, &[7, 8, 9]);

    // An existing dataset is not overwritten.
    let again = export_minari(&root, &random, &out);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
}

#[test]
fn datasets_minari_unmappable_input_is_refused_by_name() {
    let dir = common::scratch("refused");
    let root = dir.join("minari");
    let out = dir.join("out.safetensors");
    let out_str = out.to_str().unwrap();
    let refused = |args: &[&str], needles: &[&str], code: i32| {
        let output = headstart(&root, args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(code), "{args:?}: {stderr}");
        for needle in needles {
            assert!(
                stderr.contains(needle),
                "{args:?}: no {needle:?} in {stderr}"
            );
        }
        // Nothing written, not even a temporary file.
        assert!(!out.exists());
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            1,
            "only minari/ in {}",
            dir.display()
        );
    };
    peer("cartpole", &root, "tests/cartpole-v0", &[]);
    let cartpole = root.join("tests/cartpole-v0");
    refused(
        &[
            "demos",
            "import-minari",
            "tests/cartpole-v0",
            "--out",
            out_str,
        ],
        &[cartpole.to_str().unwrap(), "CartPole-v1"],
        2,
    );
    // A dict observation with a field headstart's image cannot carry.
    peer(
        "dict",
        &root,
        "tests/empty/extra-v0",
        &[
            "--env",
            "MiniGrid-Empty-5x5-v0",
            "--episodes",
            "2",
            "--seed",
            "3",
            "--extra-field",
        ],
    );
    refused(
        &[
            "demos",
            "import-minari",
            "tests/empty/extra-v0",
            "--out",
            out_str,
        ],
        &["tests/empty/extra-v0", "episode 0", "observations/carrying"],
        2,
    );
    refused(
        &[
            "demos",
            "import-minari",
            "tests/no-such-v0",
            "--out",
            out_str,
        ],
        &["tests/no-such-v0", root.to_str().unwrap()],
        2,
    );
    // Episodes reset without a seed and without minari's autoseed: their levels are unknown. The refusal comes while the
    // peer still has episodes to send (more than a pipe holds), so it must not wait on it.
    peer(
        "collect",
        &root,
        "tests/doorkey/unseeded-v0",
        &[
            "--env",
            "MiniGrid-DoorKey-5x5-v0",
            "--episodes",
            "8",
            "--seed",
            "5",
            "--seeding",
            "first",
        ],
    );
    refused(
        &[
            "demos",
            "import-minari",
            "tests/doorkey/unseeded-v0",
            "--out",
            out_str,
        ],
        &["tests/doorkey/unseeded-v0", "episode 1", "seed"],
        2,
    );
    // Without Python's minari the error says what to install and where to point.
    let output = Command::new(EXE)
        .args([
            "demos",
            "import-minari",
            "tests/cartpole-v0",
            "--out",
            out_str,
        ])
        .env("MINARI_DATASETS_PATH", &root)
        .env("HEADSTART_PYTHON", dir.join("no-python"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("HEADSTART_PYTHON") && stderr.contains("minari"),
        "{stderr}"
    );
}

#[test]
fn datasets_minari_export_refuses_levels_minigrid_cannot_rebuild() {
    let dir = common::scratch("gym021");
    let root = dir.join("minari");
    let file = dir.join("gym021.safetensors");
    json_of(&headstart(
        &root,
        &[
            "demos",
            "generate",
            "--task",
            "MiniGrid-Empty-5x5-v0",
            "--policy",
            "random",
            "--episodes",
            "1",
            "--rng",
            "gym021",
            "--out",
            file.to_str().unwrap(),
        ],
    ));
    let out = root.join("headstart/empty-v0");
    let output = export_minari(&root, &file, &out);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("gym021") && stderr.contains(file.to_str().unwrap()),
        "{stderr}"
    );
    assert!(!out.exists());
    // A directory that is not <root>/<namespace>/<name>-v<N>.
    let bot = common::workspace().join("data/O1Dlhb_bot.safetensors");
    let flat = dir.join("flat");
    let output = export_minari(&root, &bot, &flat);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("<namespace>/<name>-v<N>"), "{stderr}");
    assert!(!flat.exists());
}
