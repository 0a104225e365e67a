//! The `sweep-run.json` marker of a run folder: what it records once a run finished (or
//! failed twice), and how a sweep reads it back to resume (done, failed before, to do).

use anyhow::Context;
use serde_json::{Value, json};

use super::planned::Planned;
use crate::cmd::bad_input;

/// Name of the marker a finished run leaves in its folder.
pub(super) const MARKER: &str = "sweep-run.json";

/// What a run folder holds at the start of a sweep.
pub(super) enum Found {
    Done(Value),
    FailedBefore,
    ToDo,
}

/// Reads a run folder's marker, or the archive's when the folder has none; a marker from a
/// different plan is refused (the folder holds another experiment's result, which a sweep
/// must not overwrite).
pub(super) fn found(run: &Planned) -> anyhow::Result<Found> {
    let path = run.dir.join(MARKER);
    let path = match &run.archived {
        Some(archived) if !path.exists() && archived.join(MARKER).exists() => archived.join(MARKER),
        _ => path,
    };
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Found::ToDo);
    };
    let marker: Value = serde_json::from_str(&text)
        .map_err(|e| bad_input(format!("{}: not a sweep marker: {e}", path.display())))?;
    if marker["plan_sha256"] != run.plan_sha256.as_str() {
        return Err(bad_input(format!(
            "{}: made by a different config or overrides than {} seed {} now resolve to; \
             move it away or sweep into another --out",
            path.display(),
            run.config_path,
            run.seed
        )));
    }
    Ok(match marker["status"].as_str() {
        Some("done") => Found::Done(marker),
        _ => Found::FailedBefore,
    })
}

pub(super) fn write_marker(
    run: &Planned,
    status: &str,
    wall_s: f64,
    summary: Option<&Value>,
) -> anyhow::Result<()> {
    let marker = json!({
        "status": status,
        "config": run.config_path,
        "name": run.name,
        "seed": run.seed,
        "inputs": run.inputs,
        "plan_sha256": run.plan_sha256,
        "frames": summary.and_then(|s| s["frames"].as_u64()),
        "final_weights_sha256": final_weights(&run.dir),
        "wall_s": wall_s,
        "summary": summary,
    });
    let path = run.dir.join(MARKER);
    headstart_learner::checkpoint::write_atomic(&path, format!("{marker}\n").as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// The last metrics row's `weights_sha256`: two sweeps of the same plan can compare it.
fn final_weights(dir: &std::path::Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl")).ok()?;
    let last = text.lines().rev().find(|l| l.contains("weights_sha256"))?;
    let row: Value = serde_json::from_str(last).ok()?;
    row["weights_sha256"].as_str().map(str::to_owned)
}
