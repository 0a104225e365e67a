//! `--archive`: what a figure needs of a finished run (marker, config, a gzipped cut of its
//! metrics), small enough to commit.

use std::io::Write;

use serde_json::{Value, json};

use super::marker::MARKER;

/// Columns of a metrics row that the archive keeps: what figures and summaries read, and the
/// BC-only row. `wall_s` is rounded to 0.1 s (full precision triples the file).
const CURVE_COLUMNS: [&str; 13] = [
    "event",
    "frames",
    "return_mean100",
    "success_rate100",
    "levels_solved",
    "episodes_in_window",
    "episodes_total",
    "test_return",
    "wall_s",
    "pretrain_eval_return",
    "pretrain_eval_success",
    "pretrain_eval_test_return",
    "pretrain_eval_episodes",
];

/// Copies a finished run's marker and config and writes its `curve.jsonl.gz`.
pub(super) fn archive(dir: &std::path::Path, archived: &std::path::Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(archived)?;
    let text = std::fs::read_to_string(dir.join("metrics.jsonl"))?;
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let row: Value = serde_json::from_str(line)?;
        let mut kept: serde_json::Map<String, Value> = CURVE_COLUMNS
            .iter()
            .filter_map(|&key| Some((key.to_owned(), row.get(key)?.clone())))
            .collect();
        if let Some(wall) = kept.get("wall_s").and_then(Value::as_f64) {
            kept.insert("wall_s".into(), json!((wall * 10.0).round() / 10.0));
        }
        writeln!(gz, "{}", Value::Object(kept))?;
    }
    headstart_learner::checkpoint::write_atomic(&archived.join(CURVE_FILE), &gz.finish()?)?;
    std::fs::copy(dir.join("config.toml"), archived.join("config.toml"))?;
    // The marker last: an archive folder with a marker is complete.
    std::fs::copy(dir.join(MARKER), archived.join(MARKER))?;
    Ok(())
}

/// The archived curve of a run (`--archive`): metrics rows cut to [`CURVE_COLUMNS`].
pub const CURVE_FILE: &str = "curve.jsonl.gz";
