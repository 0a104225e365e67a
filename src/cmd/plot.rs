//! `headstart plot RUN_DIR...`: `curve.png` (return_mean100 against frames) from each run
//! folder's `metrics.jsonl`; `headstart train` writes the same file at the end of a run.
//! `--x wall` puts wall-clock seconds (the rows' `wall_s`) on the x axis instead
//! (`curve-wall.png`); `--out F.png` draws all the runs into one chart with a legend.
//! `--sweep DIR` draws the paper's figures from a sweep's runs instead (`figures.rs`).

mod chart;

use std::io::BufRead;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use super::bad_input;

pub use chart::{PALETTE, write_bars, write_chart, write_curve};

#[derive(Args, Debug)]
pub struct PlotArgs {
    /// Run folders holding a `metrics.jsonl`.
    #[arg(required_unless_present = "sweep", conflicts_with = "sweep")]
    pub runs: Vec<PathBuf>,
    /// A `headstart sweep --out` folder: draw the paper's figures (mean +- std over seeds,
    /// BC-only dashed) into `--out-dir`.
    #[arg(long)]
    pub sweep: Option<PathBuf>,
    /// With --sweep: which figures (comma-separated; default all that have runs).
    #[arg(long, value_delimiter = ',', requires = "sweep")]
    pub figures: Vec<String>,
    /// With --sweep: where the figures go.
    #[arg(long, default_value = "docs/reproduction", requires = "sweep")]
    pub out_dir: PathBuf,
    /// With --sweep: print one JSON line per config (final return, BC-only return, frames
    /// to the figure's threshold; mean +- std over seeds) instead of drawing.
    #[arg(long, requires = "sweep")]
    pub summary: bool,
    /// The x axis: `frames` or `wall` (seconds since the run started).
    #[arg(long, default_value = "frames")]
    pub x: XAxis,
    /// Draw every run into this one PNG (legend: the folder names) instead of one per run.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What a chart's x axis measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum XAxis {
    /// Environment frames.
    Frames,
    /// Wall-clock seconds (`wall_s`).
    Wall,
}

impl XAxis {
    pub fn name(self) -> &'static str {
        match self {
            XAxis::Frames => "frames",
            XAxis::Wall => "wall",
        }
    }

    fn label(self) -> &'static str {
        match self {
            XAxis::Frames => "frames",
            XAxis::Wall => "wall-clock seconds",
        }
    }
}

/// One run's curve: (frames, wall_s, return_mean100) of every row with a return.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64, f64)>,
}

impl Series {
    /// Reads `dir/metrics.jsonl`.
    pub fn read(dir: &Path, label: &str) -> anyhow::Result<Series> {
        let metrics = dir.join("metrics.jsonl");
        if !metrics.is_file() {
            return Err(bad_input(format!("{}: no metrics.jsonl", dir.display())));
        }
        Ok(Series {
            label: label.to_owned(),
            points: read_rows(&metrics)?,
        })
    }

    fn xy(&self, axis: XAxis) -> Vec<(f64, f64)> {
        self.points
            .iter()
            .map(|&(frames, wall, ret)| match axis {
                XAxis::Frames => (frames, ret),
                XAxis::Wall => (wall, ret),
            })
            .collect()
    }
}

fn folder_label(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    if let Some(sweep) = &args.sweep {
        if args.summary {
            for line in super::figures::summaries(sweep)? {
                println!("{line}");
            }
            return Ok(());
        }
        let drawn = super::figures::draw_figures(sweep, &args.figures, &args.out_dir)?;
        if drawn.is_empty() {
            return Err(bad_input(format!(
                "{}: no finished run of any figure's configs",
                sweep.display()
            )));
        }
        for (figure, path, configs) in drawn {
            println!(
                "{}",
                serde_json::json!({"figure": figure, "png": path.display().to_string(), "configs": configs})
            );
        }
        return Ok(());
    }
    if let Some(out) = &args.out {
        let series = args
            .runs
            .iter()
            .map(|dir| Series::read(dir, &folder_label(dir)))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let title = format!("return_mean100 vs {}", args.x.label());
        write_chart(&series, args.x, &title, out)?;
        println!(
            "{}",
            serde_json::json!({"curve": out.display().to_string(), "runs": series.len()})
        );
        return Ok(());
    }
    if args.x == XAxis::Wall {
        for dir in &args.runs {
            let series = Series::read(dir, &folder_label(dir))?;
            let out = dir.join("curve-wall.png");
            write_chart(
                std::slice::from_ref(&series),
                XAxis::Wall,
                &series.label,
                &out,
            )?;
            println!(
                "{}",
                serde_json::json!({"curve": out.display().to_string(), "points": series.points.len()})
            );
        }
        return Ok(());
    }
    for dir in &args.runs {
        let metrics = dir.join("metrics.jsonl");
        if !metrics.is_file() {
            return Err(bad_input(format!("{}: no metrics.jsonl", dir.display())));
        }
        let points = read_curve(&metrics)?;
        let test = read_test_curve(&metrics)?;
        let out = dir.join("curve.png");
        let title = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        write_curve(&points, &test, &title, &out)?;
        println!(
            "{}",
            serde_json::json!({"curve": out.display().to_string(), "points": points.len()})
        );
    }
    Ok(())
}

/// (frames, return_mean100) of every row that has both.
pub fn read_curve(metrics: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    Ok(read_rows(metrics)?
        .into_iter()
        .map(|(frames, _, ret)| (frames, ret))
        .collect())
}

/// (frames, test_return) of every row with an evaluation.
pub fn read_test_curve(metrics: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(metrics)
        .with_context(|| format!("reading {}", metrics.display()))?;
    Ok(text
        .lines()
        .filter_map(|line| serde_json::from_str::<serde_json::Value>(line).ok())
        .filter_map(|row| Some((row["frames"].as_f64()?, row["test_return"].as_f64()?)))
        .collect())
}

/// (frames, wall_s or NaN, return_mean100) of every row that has frames and a return.
fn read_rows(metrics: &Path) -> anyhow::Result<Vec<(f64, f64, f64)>> {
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
            points.push((frames, row["wall_s"].as_f64().unwrap_or(f64::NAN), ret));
        }
    }
    Ok(points)
}
