//! `headstart plot --sweep DIR`: the paper's figures from a sweep's runs. Each line is one
//! config: the mean over its seeds of the full-window training return (`return_mean100`,
//! null until 100 episodes have finished) against frames, a band of +- one sample standard
//! deviation, and the BC-only evaluation after pre-training (the `pretrain_eval` row) as a
//! dashed horizontal line in the same colour. A frame count is drawn only where every seed
//! has a full window, so the mean never mixes a lucky partial window into the others.
//!
//! `--summary` prints one JSON line per config instead: the final return and the frames at
//! which each seed first reached a threshold (mean +- std over the seeds that reached it),
//! the numbers `docs/REPRODUCTION.md` quotes.

mod draw;
mod group;
mod table;
#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::Value;

use super::bad_input;
use draw::draw;
use group::Group;
use table::{FIGURES, Metric};

/// The figures named (all when empty) from `sweep`, as `out_dir/<figure>.png`; a figure with
/// no finished run of its own configs (the PPO baseline aside) is left out. Returns (figure, png, configs drawn).
pub fn draw_figures(
    sweep: &Path,
    names: &[String],
    out_dir: &Path,
) -> anyhow::Result<Vec<(String, PathBuf, usize)>> {
    for name in names {
        if !FIGURES.iter().any(|f| f.name == name) {
            let known: Vec<&str> = FIGURES.iter().map(|f| f.name).collect();
            return Err(bad_input(format!(
                "--figures: no figure {name:?}; known: {}",
                known.join(", ")
            )));
        }
    }
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut drawn = Vec::new();
    for figure in FIGURES
        .iter()
        .filter(|f| names.is_empty() || names.iter().any(|n| n == f.name))
    {
        let mut groups = Vec::new();
        for &(config, label) in figure.lines {
            let group = Group::read(sweep, config, figure.metric)?;
            if !group.seeds.is_empty() {
                groups.push((group, label));
            }
        }
        // A figure is its experiment's: the PPO-only baseline alone does not make one.
        if !groups
            .iter()
            .any(|(g, _)| figure.name == "ppo-only" || !g.config.starts_with("ppo-"))
        {
            continue;
        }
        let path = out_dir.join(format!("{}.png", figure.name));
        draw(&groups, figure, &path)?;
        drawn.push((figure.name.to_owned(), path, groups.len()));
    }
    Ok(drawn)
}

/// Every config folder in `sweep` with a finished run, and the threshold its figure quotes.
pub fn summaries(sweep: &Path) -> anyhow::Result<Vec<Value>> {
    let entries = std::fs::read_dir(sweep)
        .map_err(|e| bad_input(format!("--sweep {}: {e}", sweep.display())))?;
    let mut configs: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    configs.sort();
    let mut out = Vec::new();
    for config in configs {
        let group = Group::read(sweep, &config, Metric::Return)?;
        if group.seeds.is_empty() {
            continue;
        }
        let threshold = FIGURES
            .iter()
            .find(|f| f.metric == Metric::Return && f.lines.iter().any(|l| l.0 == config))
            .map(|f| f.threshold)
            .unwrap_or(0.5);
        out.push(group.summary(threshold));
    }
    Ok(out)
}
