//! Live conformance: fresh random level seeds, drawn here, run through the real Python
//! minigrid 3.2.0 (scripts/python/minigrid_conformance.py live) and replayed in Rust, so the
//! committed fixtures cannot go stale unnoticed. Set HEADSTART_LIVE_SEED to reproduce a run.

mod minigrid_support;

use std::path::PathBuf;
use std::process::Command;
use std::time::{SystemTime, UNIX_EPOCH};

use headstart_envs::minigrid::Task;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde_json::Value;

/// `HEADSTART_PYTHON`, else the project venv; a missing interpreter fails the test.
pub fn python() -> PathBuf {
    let path = std::env::var_os("HEADSTART_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| minigrid_support::workspace_root().join(".venv/bin/python"));
    assert!(
        path.exists(),
        "Python interpreter {} not found: run scripts/setup.sh (it creates .venv with minigrid 3.2.0), \
         or point HEADSTART_PYTHON at one",
        path.display()
    );
    path
}

/// Level seeds per (task, RNG backend); MN12S10 resets cost Python ~130 ms each.
const SEEDS_PER_CASE: usize = 2;

#[test]
fn fresh_random_seeds_match_python_minigrid() {
    let run_seed = std::env::var("HEADSTART_LIVE_SEED")
        .ok()
        .map(|s| {
            s.parse::<u64>()
                .expect("HEADSTART_LIVE_SEED must be an integer")
        })
        .unwrap_or_else(|| {
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!("live MiniGrid comparison, HEADSTART_LIVE_SEED={run_seed}");
    let mut rng = Pcg64::seed_from_u64(run_seed);

    let mut cases = Vec::new();
    for task in Task::all() {
        for backend in ["numpy", "gym021"] {
            for k in 0..SEEDS_PER_CASE {
                // One seed in the paper's level range, one anywhere in u64.
                let seed: u64 = if k == 0 {
                    rng.random_range(0..10_000)
                } else {
                    rng.random()
                };
                cases.push(format!("{},{backend},{seed}", task.info.gym_id));
            }
        }
    }
    let script = minigrid_support::workspace_root().join("scripts/python/minigrid_conformance.py");
    let mut command = Command::new(python());
    command.arg(&script).arg("live");
    for case in &cases {
        command.arg("--case").arg(case);
    }
    let output = command.output().expect("failed to start Python");
    assert!(
        output.status.success(),
        "Python reference failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );

    let stdout = String::from_utf8(output.stdout).unwrap();
    let records: Vec<Value> = stdout
        .lines()
        .map(|line| serde_json::from_str(line).unwrap())
        .collect();
    assert_eq!(
        records.len(),
        cases.len(),
        "Python answered {} of {} cases",
        records.len(),
        cases.len()
    );
    let failures: Vec<String> = records
        .iter()
        .filter_map(|record| minigrid_support::replay_record(record).err())
        .collect();
    assert!(
        failures.is_empty(),
        "HEADSTART_LIVE_SEED={run_seed}: {} of {} live cases differ:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}
