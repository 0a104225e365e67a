//! One config's finished seeds in a sweep folder (`metrics.jsonl` or the archived curve),
//! their mean +- std band, and the numbers `--summary` prints.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::{Value, json};

use super::table::Metric;
use crate::cmd::bad_input;

/// One finished seed of one config.
pub(super) struct SeedRun {
    seed: u64,
    /// (frames, value) of every row with a value in the group's [`Metric`] column.
    curve: Vec<(u64, f64)>,
    /// The BC-only evaluation on the training levels, when the run pre-trained.
    pub(super) bc_only: Option<f64>,
}

/// All finished seeds of one config in a sweep folder.
pub struct Group {
    pub config: String,
    pub(super) seeds: Vec<SeedRun>,
}

impl Group {
    /// Reads `sweep/<config>/s*/`, the runs whose sweep marker says done, each as its
    /// `metric` column against frames.
    pub fn read(sweep: &Path, config: &str, metric: Metric) -> anyhow::Result<Group> {
        let mut seeds = Vec::new();
        let dir = sweep.join(config);
        if let Ok(entries) = std::fs::read_dir(&dir) {
            let mut dirs: Vec<PathBuf> = entries.filter_map(|e| Some(e.ok()?.path())).collect();
            dirs.sort();
            for run in dirs {
                let marker = std::fs::read_to_string(run.join("sweep-run.json"))
                    .ok()
                    .and_then(|t| serde_json::from_str::<Value>(&t).ok());
                let Some(marker) = marker.filter(|m| m["status"] == "done") else {
                    continue;
                };
                let seed = marker["seed"].as_u64().unwrap_or(0);
                seeds.push(read_seed(&run, seed, metric)?);
            }
        }
        seeds.sort_by_key(|s| s.seed);
        Ok(Group {
            config: config.to_owned(),
            seeds,
        })
    }

    /// (frames, mean, sample std) at every frame count where all seeds have a full window.
    pub(super) fn band(&self) -> Vec<(f64, f64, f64)> {
        let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
        for seed in &self.seeds {
            for &(frames, ret) in &seed.curve {
                at.entry(frames).or_default().push(ret);
            }
        }
        at.into_iter()
            .filter(|(_, values)| values.len() == self.seeds.len())
            .map(|(frames, values)| {
                let (mean, std) = mean_std(&values);
                (frames as f64, mean, std)
            })
            .collect()
    }

    /// The numbers a claim quotes: final value (a return when the group was read for
    /// [`Metric::Return`]), BC-only return, frames to `threshold`.
    pub fn summary(&self, threshold: f64) -> Value {
        let finals: Vec<f64> = self
            .seeds
            .iter()
            .filter_map(|s| s.curve.last().map(|p| p.1))
            .collect();
        let reached: Vec<f64> = self
            .seeds
            .iter()
            .filter_map(|s| {
                s.curve
                    .iter()
                    .find(|p| p.1 >= threshold)
                    .map(|p| p.0 as f64)
            })
            .collect();
        let bc_only: Vec<f64> = self.seeds.iter().filter_map(|s| s.bc_only).collect();
        let stat = |values: &[f64]| -> Value {
            if values.is_empty() {
                return Value::Null;
            }
            let (mean, std) = mean_std(values);
            json!({"mean": mean, "std": std, "n": values.len()})
        };
        json!({
            "config": self.config,
            "seeds": self.seeds.iter().map(|s| s.seed).collect::<Vec<_>>(),
            "frames": self.seeds.iter().filter_map(|s| s.curve.last().map(|p| p.0)).max(),
            "final_return": stat(&finals),
            "final_returns": finals,
            "bc_only_return": stat(&bc_only),
            "threshold": threshold,
            "frames_to_threshold": stat(&reached),
            "seeds_reaching_threshold": reached.len(),
        })
    }
}

/// A run's rows: its `metrics.jsonl`, or the archived `curve.jsonl.gz` (`sweep --archive`).
fn read_seed(run: &Path, seed: u64, metric: Metric) -> anyhow::Result<SeedRun> {
    let mut metrics = run.join("metrics.jsonl");
    let text = if metrics.is_file() {
        std::fs::read_to_string(&metrics)
            .with_context(|| format!("reading {}", metrics.display()))?
    } else {
        metrics = run.join(crate::cmd::sweep::CURVE_FILE);
        let file = std::fs::File::open(&metrics).with_context(|| {
            format!(
                "{}: neither metrics.jsonl nor {}",
                run.display(),
                crate::cmd::sweep::CURVE_FILE
            )
        })?;
        let mut text = String::new();
        std::io::Read::read_to_string(&mut flate2::read::GzDecoder::new(file), &mut text)
            .with_context(|| format!("reading {}", metrics.display()))?;
        text
    };
    let mut curve = Vec::new();
    let mut bc_only = None;
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let row: Value = serde_json::from_str(line)
            .map_err(|e| bad_input(format!("{} line {}: {e}", metrics.display(), n + 1)))?;
        if let Some(ret) = row["pretrain_eval_return"].as_f64() {
            bc_only = Some(ret);
        }
        if let (Some(frames), Some(value)) = (row["frames"].as_u64(), row[metric.column()].as_f64())
        {
            curve.push((frames, value));
        }
    }
    Ok(SeedRun {
        seed,
        curve,
        bc_only,
    })
}

/// Mean and sample standard deviation (n - 1; 0 for one value).
pub(super) fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}
