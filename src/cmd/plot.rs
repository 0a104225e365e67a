//! `headstart plot RUN_DIR...`: `curve.png` (return_mean100 against frames) from each run
//! folder's `metrics.jsonl`; `headstart train` writes the same file at the end of a run.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use plotters::prelude::*;

use super::bad_input;

#[derive(Args, Debug)]
pub struct PlotArgs {
    /// Run folders holding a `metrics.jsonl`.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
}

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    for dir in &args.runs {
        let metrics = dir.join("metrics.jsonl");
        if !metrics.is_file() {
            return Err(bad_input(format!("{}: no metrics.jsonl", dir.display())));
        }
        let points = read_curve(&metrics)?;
        let out = dir.join("curve.png");
        let title = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        write_curve(&points, &title, &out)?;
        println!(
            "{}",
            serde_json::json!({"curve": out.display().to_string(), "points": points.len()})
        );
    }
    Ok(())
}

/// (frames, return_mean100) of every row that has both.
pub fn read_curve(metrics: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let file =
        std::fs::File::open(metrics).with_context(|| format!("opening {}", metrics.display()))?;
    let mut points = Vec::new();
    for (n, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let row: serde_json::Value = serde_json::from_str(&line)
            .map_err(|e| bad_input(format!("{} line {}: {e}", metrics.display(), n + 1)))?;
        if let (Some(frames), Some(ret)) = (row["frames"].as_f64(), row["return_mean100"].as_f64())
        {
            points.push((frames, ret));
        }
    }
    Ok(points)
}

/// A line chart of `points` (frames, return) as a PNG.
pub fn write_curve(points: &[(f64, f64)], title: &str, path: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let max_frames = points.iter().map(|p| p.0).fold(1.0, f64::max);
    let (lo, hi) = points
        .iter()
        .map(|p| p.1)
        .fold((0.0f64, 1.0f64), |(lo, hi), r| (lo.min(r), hi.max(r)));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..max_frames, lo..hi)
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("frames")
        .y_desc("return_mean100")
        .draw()
        .map_err(plot_error)?;
    chart
        .draw_series(LineSeries::new(points.iter().copied(), &BLUE))
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

fn plot_error<E: std::fmt::Display>(error: E) -> anyhow::Error {
    anyhow::anyhow!("drawing the curve: {error}")
}
