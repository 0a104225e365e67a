//! Shared by the Procgen integration tests: the real library, the real Python reference
//! (procgen's own gym3 env, via scripts/python/procgen_reference.py) and a record format
//! both sides produce, so a test is "run it both ways, compare".

#![allow(dead_code)] // each test file uses a different subset

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use headstart_envs::procgen::{
    DistributionMode, Game, LibenvHandle, ProcgenLibrary, ProcgenOptions, locate,
};
use rand::Rng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The library, or a failure that says how to install it (never a silent skip).
pub fn library() -> &'static ProcgenLibrary {
    ProcgenLibrary::get().unwrap_or_else(|error| {
        panic!("Procgen tests need procgen-mirror installed: {error} (run scripts/setup.sh)")
    })
}

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The interpreter with procgen installed (`HEADSTART_PYTHON`, default `.venv/bin/python`).
pub fn python() -> PathBuf {
    let python = locate::python_interpreter();
    assert!(
        python.exists(),
        "Python interpreter {} not found: run scripts/setup.sh (or set HEADSTART_PYTHON)",
        python.display()
    );
    python
}

/// One run, in the JSON shape procgen_reference.py reads.
#[derive(Debug, Clone, Serialize)]
pub struct Run {
    pub game: String,
    pub num: usize,
    pub num_levels: u32,
    pub start_level: u32,
    pub distribution_mode: String,
    pub rand_seed: u32,
    pub num_threads: usize,
    pub center_agent: bool,
    pub use_backgrounds: bool,
    pub actions: Vec<Vec<u8>>,
}

impl Run {
    /// `steps` seeded-random actions for `options.num_envs` slots.
    pub fn random(options: &ProcgenOptions, steps: usize, action_seed: u64) -> Run {
        let mut rng = Pcg64::new(u128::from(action_seed), 0xa02b_dbf7_bb3c_0a7a);
        let actions = (0..steps)
            .map(|_| {
                (0..options.num_envs)
                    .map(|_| rng.random_range(0..15u8))
                    .collect()
            })
            .collect();
        Run::from_options(options, actions)
    }

    pub fn from_options(options: &ProcgenOptions, actions: Vec<Vec<u8>>) -> Run {
        Run {
            game: options.game.name().to_owned(),
            num: options.num_envs,
            num_levels: options.num_levels,
            start_level: options.start_level,
            distribution_mode: options.distribution_mode.name().to_owned(),
            rand_seed: options.rand_seed,
            num_threads: options.num_threads,
            center_agent: options.center_agent,
            use_backgrounds: options.use_backgrounds,
            actions,
        }
    }

    pub fn options(&self) -> ProcgenOptions {
        ProcgenOptions {
            game: self.game.parse::<Game>().unwrap(),
            num_envs: self.num,
            num_levels: self.num_levels,
            start_level: self.start_level,
            distribution_mode: self.distribution_mode.parse::<DistributionMode>().unwrap(),
            rand_seed: self.rand_seed,
            center_agent: self.center_agent,
            use_backgrounds: self.use_backgrounds,
            num_threads: self.num_threads,
        }
    }
}

/// What one step (t=0: the first observation) looked like, per env slot.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct StepRecord {
    pub run: usize,
    pub t: usize,
    pub obs_sha256: Vec<String>,
    pub reward: Vec<f32>,
    pub first: Vec<bool>,
    pub prev_level_seed: Vec<i32>,
    pub prev_level_complete: Vec<bool>,
    pub level_seed: Vec<i32>,
}

pub fn frame_sha256(frame: &[u8]) -> String {
    hex::encode(Sha256::digest(frame))
}

fn record(run: usize, t: usize, handle: &LibenvHandle) -> StepRecord {
    StepRecord {
        run,
        t,
        obs_sha256: handle
            .observations()
            .chunks(64 * 64 * 3)
            .map(frame_sha256)
            .collect(),
        reward: handle.rewards().to_vec(),
        first: handle.first().iter().map(|&f| f != 0).collect(),
        prev_level_seed: handle.prev_level_seeds().to_vec(),
        prev_level_complete: handle
            .prev_level_complete()
            .iter()
            .map(|&c| c != 0)
            .collect(),
        level_seed: handle.level_seeds().to_vec(),
    }
}

/// Runs `run` through the Rust handle (the run's index is `index`).
pub fn run_rust(index: usize, run: &Run, num_threads: usize) -> Vec<StepRecord> {
    let options = ProcgenOptions {
        num_threads,
        ..run.options()
    };
    let mut handle = LibenvHandle::with_library(library(), options).expect("valid options");
    let mut records = vec![record(index, 0, &handle)];
    for (t, actions) in run.actions.iter().enumerate() {
        handle.step(actions).expect("valid actions");
        records.push(record(index, t + 1, &handle));
    }
    records
}

/// Runs all `runs` in one Python process with procgen's own gym3 env.
pub fn run_python(runs: &[Run]) -> Vec<StepRecord> {
    let script = workspace_root().join("scripts/python/procgen_reference.py");
    let mut child = Command::new(python())
        .arg(&script)
        .arg("runs")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|error| {
            panic!(
                "cannot start {}: {error} (run scripts/setup.sh)",
                script.display()
            )
        });
    let request = serde_json::to_vec(runs).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    // Write from a thread so a large request cannot deadlock against a full stdout pipe.
    let writer = std::thread::spawn(move || stdin.write_all(&request));
    let output = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(
        output.status.success(),
        "procgen_reference.py failed ({}); is procgen-mirror installed? run scripts/setup.sh\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout)
        .unwrap()
        .lines()
        .map(|line| serde_json::from_str(line).unwrap_or_else(|e| panic!("bad line {line:?}: {e}")))
        .collect()
}

/// Asserts two record streams are identical, reporting the first differing step.
pub fn assert_same_records(rust: &[StepRecord], python: &[StepRecord], what: &str) {
    for (r, p) in rust.iter().zip(python) {
        assert_eq!(
            r, p,
            "{what}: Rust and Python differ at run {} step {}",
            r.run, r.t
        );
    }
    assert_eq!(
        rust.len(),
        python.len(),
        "{what}: different numbers of steps"
    );
}

/// Number of episode ends seen in `records` (to make sure a test exercised resets).
pub fn episode_ends(records: &[StepRecord]) -> usize {
    records
        .iter()
        .skip(1)
        .map(|r| r.first.iter().filter(|&&f| f).count())
        .sum()
}
