//! `headstart train CONFIG --resume`: what a run dir must hold to be continued. The run's
//! state is already durable for the faults a run survives on its own (docs/ARCHITECTURE.md,
//! "Faults"): the learner's checkpoint, the buffer server's data dir and the actors' slot
//! state. A resume is every role restarted at once on that state, so a killed run (a lost
//! session, a rebooted machine) goes on from its last checkpoint instead of from frame 0.

use std::path::Path;

use crate::cmd::bad_input;

/// The learner's checkpoint in a run dir (written by the learner role, `--run-dir`).
pub const CHECKPOINT: &str = "checkpoints/latest.safetensors";

/// Whether `run_dir` holds a run that `--resume` can continue (its learner checkpointed).
pub fn resumable(run_dir: &Path) -> bool {
    run_dir.join(CHECKPOINT).is_file() && run_dir.join("config.toml").is_file()
}

/// Checks that `run_dir` holds a run of this very config (`resolved_toml`, as the first
/// launch wrote it to `config.toml`, its transport comment aside: the shm uplink's name is
/// new each launch) with a learner checkpoint; a clear error otherwise.
pub fn check(run_dir: &Path, resolved_toml: &str) -> anyhow::Result<()> {
    let place = run_dir.display();
    if !resumable(run_dir) {
        return Err(bad_input(format!(
            "--resume: {place} holds no run to continue (no config.toml or {CHECKPOINT}); \
             start it without --resume"
        )));
    }
    let saved_path = run_dir.join("config.toml");
    let saved = std::fs::read_to_string(&saved_path).map_err(|e| {
        bad_input(format!(
            "--resume: cannot read {}: {e}",
            saved_path.display()
        ))
    })?;
    if without_transport(&saved) != without_transport(resolved_toml) {
        return Err(bad_input(format!(
            "--resume: {} was written for another config or other overrides; resume with \
             the same ones, or start a new run dir",
            saved_path.display()
        )));
    }
    Ok(())
}

/// A run dir's `config.toml` without its first line, the transport comment
/// (`resolve::resolved_toml`).
fn without_transport(toml: &str) -> &str {
    match toml.strip_prefix("# transport = ") {
        Some(rest) => rest.split_once('\n').map_or("", |(_, config)| config),
        None => toml,
    }
}
