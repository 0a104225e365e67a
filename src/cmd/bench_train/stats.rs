//! The numbers of the bench: a run's metrics series, its online fps and time to the target
//! return, the fps ratios and their medians over rounds, and the machine's load average.

use std::io::BufRead;
use std::path::Path;

use anyhow::Context;
use serde_json::{Value, json};

/// Per pair (in first-seen order): every round's fps of both sides, their medians, and the
/// ratio of the medians.
pub(super) fn summarize(ratios: &[Value]) -> Value {
    let mut names: Vec<&str> = Vec::new();
    for r in ratios {
        let name = r["name"].as_str().unwrap_or_default();
        if !names.contains(&name) {
            names.push(name);
        }
    }
    let median = |mut xs: Vec<f64>| -> Option<f64> {
        xs.sort_by(f64::total_cmp);
        let n = xs.len();
        match n {
            0 => None,
            _ if n % 2 == 1 => Some(xs[n / 2]),
            _ => Some((xs[n / 2 - 1] + xs[n / 2]) / 2.0),
        }
    };
    let summary: Vec<Value> = names
        .into_iter()
        .map(|name| {
            let pick = |key: &str| -> Vec<f64> {
                ratios
                    .iter()
                    .filter(|r| r["name"] == name)
                    .filter_map(|r| r[key].as_f64())
                    .collect()
            };
            let (ours, torch) = (pick("fps"), pick("torch_fps"));
            let (ours_median, torch_median) = (median(ours.clone()), median(torch.clone()));
            let ratio = match (ours_median, torch_median) {
                (Some(a), Some(b)) if b > 0.0 => Some(a / b),
                _ => None,
            };
            json!({
                "name": name,
                "fps": ours,
                "torch_fps": torch,
                "fps_median": ours_median,
                "torch_fps_median": torch_median,
                "fps_ratio_of_medians": ratio,
            })
        })
        .collect();
    Value::Array(summary)
}

pub(super) fn ratio(name: &str, ours: &Value, torch: &Value) -> Value {
    let ratio = match (ours.as_f64(), torch.as_f64()) {
        (Some(a), Some(b)) if b > 0.0 => Some(a / b),
        _ => None,
    };
    json!({"name": name, "fps": ours, "torch_fps": torch, "fps_ratio": ratio})
}

/// (frames, wall_s, return_mean100) of every metrics row.
pub(super) fn read_series(path: &Path) -> anyhow::Result<Vec<(f64, f64, Option<f64>)>> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut out = Vec::new();
    for line in std::io::BufReader::new(file).lines() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let row: Value =
            serde_json::from_str(&line).with_context(|| format!("parsing {}", path.display()))?;
        if let (Some(frames), Some(wall)) = (row["frames"].as_f64(), row["wall_s"].as_f64()) {
            out.push((frames, wall, row["return_mean100"].as_f64()));
        }
    }
    if out.is_empty() {
        anyhow::bail!("{}: no update rows", path.display());
    }
    Ok(out)
}

/// Throughput and sample efficiency of one run from its metrics rows; `target`: the return
/// whose first crossing is reported (none: the time and frames to target are null).
pub(super) fn measure(series: &[(f64, f64, Option<f64>)], target: Option<f64>) -> Value {
    let first = series[0];
    let last = series[series.len() - 1];
    // Online fps: frames after the first update over the time after it, so that process
    // start-up, demo submission and BC pre-training are not counted.
    let fps =
        (series.len() > 1 && last.1 > first.1).then(|| (last.0 - first.0) / (last.1 - first.1));
    let reached = series
        .iter()
        .find(|(_, _, r)| target.is_some_and(|t| r.is_some_and(|r| r >= t)));
    json!({
        "frames": last.0,
        "updates": series.len(),
        "wall_s": last.1,
        "fps": fps,
        "e2e_fps": last.0 / last.1.max(1e-9),
        "return_mean100": last.2,
        "target_return": target,
        "time_to_target_s": reached.map(|p| p.1),
        "frames_to_target": reached.map(|p| p.0),
    })
}

pub(super) fn merge(into: &mut Value, from: Value) {
    if let (Value::Object(into), Value::Object(from)) = (into, from) {
        into.extend(from);
    }
}

/// The 1, 5 and 15 minute load averages (Linux), to print next to the numbers.
pub(crate) fn load_average() -> Value {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|text| {
            text.split_whitespace()
                .take(3)
                .filter_map(|v| v.parse::<f64>().ok())
                .collect::<Vec<_>>()
        })
        .map_or(Value::Null, |v| json!(v))
}
