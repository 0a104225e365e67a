//! Sync-mode determinism with BC (README, "Determinism"): `headstart train` as a service
//! with 2 actors x 2 envs, with 1 actor x 4 envs, and `headstart train --serial` with 4
//! envs give the same weights after every update, for O1Dlhb with the bundled bot demos,
//! BC pre-training and concurrent BC on the RAPID demos table that online episodes are
//! ranked into; another seed gives other weights; 16 global env slots split 1 x 16 ..
//! 16 x 1 give the serial mode's weights on both transports. Real processes (this
//! executable): the service spawns a buffer server, `demos submit`, a learner and the actors.

mod common;

use common::scratch;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_headstart");
const STEPS_PER_UPDATE: u64 = 1024;
const UPDATES: u64 = 4;
const PRETRAIN_STEPS: u64 = 50;

fn dataset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/O1Dlhb_bot.safetensors")
}

/// O1Dlhb from the bot demos: 50 pre-training steps, concurrent BC 5 x 256, 4 updates of
/// 1,024 frames (online episodes time out at 288 steps, so from update 2 on each update
/// ranks new episodes into the table before its BC); the learner and the actors share the
/// run seed, as `--serial` does.
fn write_config(dir: &Path) -> PathBuf {
    let path = dir.join("run.toml");
    std::fs::write(
        &path,
        format!(
            r#"name = "determinism"
reproduces = "test"
[env]
task = "O1Dlhb"
train_levels = {{ start = 0, count = 10000 }}
[demos]
dataset = "{}"
[learner]
pretrain_steps = {PRETRAIN_STEPS}
concurrent = true
bc_batches = 5
bc_batch_size = 256
steps_per_update = {STEPS_PER_UPDATE}
total_frames = {}
ppo = "minigrid"
[actors]
count = 2
envs = 2
"#,
            dataset().display(),
            STEPS_PER_UPDATE * UPDATES
        ),
    )
    .unwrap();
    path
}

/// The `weights_sha256` of every update row in `run_dir/metrics.jsonl` (the BC-only
/// `pretrain_eval` row before them has none).
fn weights_sequence(run_dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run_dir.join("metrics.jsonl")).unwrap();
    text.lines()
        .map(|line| serde_json::from_str::<Value>(line).unwrap())
        .filter(|row| row["event"] != "pretrain_eval")
        .map(|row| {
            row["weights_sha256"]
                .as_str()
                .unwrap_or_else(|| panic!("no weights_sha256 in {row}"))
                .to_owned()
        })
        .collect()
}

fn run(args: &[String]) {
    let out = Command::new(EXE).arg("train").args(args).output().unwrap();
    assert!(
        out.status.success(),
        "train {args:?}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn service(config: &Path, run_dir: &Path, seed: u64, actors: u64, envs: u64) -> Vec<String> {
    service_with(config, run_dir, seed, actors, envs, &[])
}

/// [`service`] with more arguments (overrides, `--transport`).
fn service_with(
    config: &Path,
    run_dir: &Path,
    seed: u64,
    actors: u64,
    envs: u64,
    extra: &[&str],
) -> Vec<String> {
    let mut args: Vec<String> = vec![
        config.display().to_string(),
        "--run-dir".into(),
        run_dir.display().to_string(),
        format!("learner.seed={seed}"),
        format!("actors.seed={seed}"),
        format!("actors.count={actors}"),
        format!("actors.envs={envs}"),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    run(&args);
    weights_sequence(run_dir)
}

fn serial(run_dir: &Path, seed: u64, extra: &[&str]) -> Vec<String> {
    serial_with(run_dir, seed, 4, STEPS_PER_UPDATE, extra)
}

/// [`serial`] with `envs` env slots and `steps_per_update` frames an update.
fn serial_with(
    run_dir: &Path,
    seed: u64,
    envs: u64,
    steps_per_update: u64,
    extra: &[&str],
) -> Vec<String> {
    let mut args: Vec<String> = [
        "--serial",
        "--task",
        "O1Dlhb",
        "--envs",
        &envs.to_string(),
        "--pretrain-steps",
        &PRETRAIN_STEPS.to_string(),
        "--bc-batches",
        "5",
        "--bc-batch-size",
        "256",
        "--steps-per-update",
        &steps_per_update.to_string(),
        "--num-train-levels",
        "10000",
        "--seed",
        &seed.to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend([
        "--demos".into(),
        dataset().display().to_string(),
        "--run-dir".into(),
        run_dir.display().to_string(),
    ]);
    args.extend(extra.iter().map(|s| s.to_string()));
    if !extra.contains(&"--max-frames") {
        args.extend([
            "--max-frames".into(),
            (steps_per_update * UPDATES).to_string(),
        ]);
    }
    run(&args);
    weights_sequence(run_dir)
}

#[test]
fn service_with_any_actor_split_matches_serial_with_bc_on_the_rapid_table() {
    let dir = scratch("splits");
    let config = write_config(&dir);
    let two_actors = service(&config, &dir.join("two"), 5, 2, 2);
    assert_eq!(two_actors.len() as u64, UPDATES);
    let one_actor = service(&config, &dir.join("one"), 5, 1, 4);
    assert_eq!(two_actors, one_actor, "2 x 2 envs vs 1 x 4 envs");
    let serial_run = serial(&dir.join("serial"), 5, &[]);
    assert_eq!(two_actors, serial_run, "service vs --serial");
    let reseeded = serial(&dir.join("reseeded"), 6, &[]);
    assert_eq!(reseeded.len() as u64, UPDATES);
    for (a, b) in two_actors.iter().zip(&reseeded) {
        assert_ne!(a, b, "seed 5 and seed 6 gave the same weights");
    }
}

/// 16 global env slots as 1 x 16, 2 x 8, 4 x 4, 8 x 2 and 16 x 1 actors x envs, on both
/// transports, give one weights column, the serial mode's with 16 envs. Issue 18: the
/// actors' MLP inference ran each actor's envs as one batch, and `gemm` picks its kernel by
/// the product's shape (up to 4 rows x 64 units: dot products; more: the packed
/// micro-kernel), which round differently, so 1 x 16 and 2 x 8 gave one column and 4 x 4
/// and 8 x 2 another from the first update on. 4 updates of 2,048 frames (128 steps a
/// slot): the first episodes time out in update 3 and are ranked into the table before
/// its BC.
#[test]
fn sixteen_slots_give_the_same_weights_for_every_actor_split_on_both_transports() {
    const STEPS: u64 = 2048;
    let dir = scratch("sixteen");
    let config = write_config(&dir);
    let steps = format!("learner.steps_per_update={STEPS}");
    let frames = format!("learner.total_frames={}", STEPS * UPDATES);
    let want = serial_with(&dir.join("serial"), 7, 16, STEPS, &[]);
    assert_eq!(want.len() as u64, UPDATES);
    for transport in ["shm", "grpc"] {
        for actors in [1, 2, 4, 8, 16] {
            let envs = 16 / actors;
            let got = service_with(
                &config,
                &dir.join(format!("{transport}-{actors}x{envs}")),
                7,
                actors,
                envs,
                &[&steps, &frames, "--transport", transport],
            );
            assert_eq!(
                got, want,
                "{actors} x {envs} envs over {transport} vs --serial --envs 16"
            );
        }
    }
}

/// `--resume` rebuilds the demos table (dataset, then every replayed update's episodes)
/// and continues bit-identically to a run that never stopped.
#[test]
fn serial_resume_with_bc_continues_bit_identically() {
    let dir = scratch("resume");
    let straight = serial(&dir.join("straight"), 3, &[]);
    let split = dir.join("split");
    let first = serial(
        &split,
        3,
        &["--max-frames", &(2 * STEPS_PER_UPDATE).to_string()],
    );
    assert_eq!(first[..], straight[..2]);
    let resumed = serial(&split, 3, &["--resume"]);
    assert_eq!(resumed, straight);
}

/// A service run killed outright (every role SIGKILLed after update 2: a lost session) and
/// started again with `--resume` ends with the weights of the same run never stopped, after
/// every update: the learner resumes from its checkpoint, the server restores its demos
/// table (pinned and ranked online episodes) from the run's data dir without the demos being
/// submitted again, and the actors take their slots up from their state dirs.
#[test]
fn a_killed_service_run_resumes_from_its_checkpoint_bit_identically() {
    let dir = scratch("service-resume");
    let config = write_config(&dir);
    let straight = service(&config, &dir.join("straight"), 5, 2, 2);
    assert_eq!(straight.len() as u64, UPDATES);

    let killed = dir.join("killed");
    let args: Vec<String> = vec![
        config.display().to_string(),
        "--run-dir".into(),
        killed.display().to_string(),
        "learner.seed=5".into(),
        "actors.seed=5".into(),
        "actors.count=2".into(),
        "actors.envs=2".into(),
    ];
    let arg_refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut first = common::Train::spawn(&arg_refs);
    first.until_where("update", |v| v["row"]["update"] == 1);
    for pid in first.pids.clone() {
        common::kill9(pid);
    }
    first.child.kill().unwrap();
    first.child.wait().unwrap();
    for pid in &first.pids {
        while common::still_running(*pid) {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
    let before = weights_sequence(&killed);
    assert!(
        !before.is_empty() && before.len() < UPDATES as usize,
        "{before:?}"
    );

    let mut resume = args.clone();
    resume.push("--resume".into());
    run(&resume);
    assert_eq!(weights_sequence(&killed), straight);

    // A resume of another config is refused and leaves the run as it was.
    let mut other = args.clone();
    other.extend(["learner.total_frames=8192".into(), "--resume".into()]);
    let out = Command::new(EXE)
        .arg("train")
        .args(&other)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("another config"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(weights_sequence(&killed), straight);
    // And so is a resume where no run is.
    let mut nothing = args.clone();
    nothing[2] = dir.join("nothing").display().to_string();
    nothing.push("--resume".into());
    let out = Command::new(EXE)
        .arg("train")
        .args(&nothing)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("no run to continue"));
}
