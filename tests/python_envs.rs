//! The `headstart_envs` Python package (python/, installed into the venv by
//! scripts/setup.sh) against the real minigrid 3.2.0: gymnasium's env checker on every task,
//! step-by-step equality of single envs and of the VectorEnv on both RNG paths, and the
//! errors for bad input (python/tests/check_envs.py). Set HEADSTART_PYTHON_ENVS_SEED to
//! reproduce a run's random seeds.

mod common;

use std::process::Command;

#[test]
fn python_package_matches_minigrid() {
    let script = common::workspace().join("python/tests/check_envs.py");
    let mut command = Command::new(common::python());
    command.arg(&script);
    if let Ok(seed) = std::env::var("HEADSTART_PYTHON_ENVS_SEED") {
        command.args(["--seed", &seed]);
    }
    let output = command.output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "{} failed ({}); a missing headstart_envs means scripts/setup.sh has not built it:\n{stderr}",
        script.display(),
        output.status
    );
    eprint!("{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    // Every task was checked and compared, and the comparisons actually stepped.
    assert_eq!(report["check_env"], 12, "{report}");
    assert!(report["single_steps"].as_u64().unwrap() > 1000, "{report}");
    assert!(
        report["vector_env_steps"].as_u64().unwrap() > 1000,
        "{report}"
    );
}
