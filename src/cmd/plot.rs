//! `headstart plot RUN_DIR...`: `curve.png` (return_mean100 against frames) from each run
//! folder's `metrics.jsonl`; `headstart train` writes the same file at the end of a run.
//! `--x wall` puts wall-clock seconds (the rows' `wall_s`) on the x axis instead
//! (`curve-wall.png`); `--out F.png` draws all the runs into one chart with a legend.
//! `--sweep DIR` draws the paper's figures from a sweep's runs instead (`figures.rs`).

use std::io::BufRead;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use plotters::prelude::*;

use super::bad_input;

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

/// A run's curve as a PNG: the training return (full 100-episode windows) and, when the
/// run had an evaluator, the test return, against frames.
pub fn write_curve(
    train: &[(f64, f64)],
    test: &[(f64, f64)],
    title: &str,
    path: &Path,
) -> anyhow::Result<()> {
    let mut curves = vec![("train return_mean100".to_owned(), train.to_vec())];
    if !test.is_empty() {
        curves.push(("test return".to_owned(), test.to_vec()));
    }
    draw_lines(curves, XAxis::Frames, "return", title, path)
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

/// Colours of the series in a chart, in order.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Several runs' return_mean100 against `axis` in one PNG, with a legend.
pub fn write_chart(series: &[Series], axis: XAxis, title: &str, path: &Path) -> anyhow::Result<()> {
    let curves: Vec<(String, Vec<(f64, f64)>)> = series
        .iter()
        .map(|s| {
            let xy = s.xy(axis).into_iter().filter(|p| p.0.is_finite()).collect();
            (s.label.clone(), xy)
        })
        .collect();
    draw_lines(curves, axis, "return_mean100", title, path)
}

/// Labelled lines in one PNG with a legend; y from min(0, lowest) to max(1, highest).
fn draw_lines(
    curves: Vec<(String, Vec<(f64, f64)>)>,
    axis: XAxis,
    y_label: &str,
    title: &str,
    path: &Path,
) -> anyhow::Result<()> {
    let all = curves.iter().flat_map(|(_, xy)| xy.iter());
    let max_x = all.clone().map(|p| p.0).fold(1e-9, f64::max);
    let (lo, hi) = all
        .map(|p| p.1)
        .fold((0.0f64, 1.0f64), |(lo, hi), r| (lo.min(r), hi.max(r)));
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..max_x, lo..hi)
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc(axis.label())
        .y_desc(y_label)
        .draw()
        .map_err(plot_error)?;
    for (i, (label, xy)) in curves.into_iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(xy, colour.stroke_width(2)))
            .map_err(plot_error)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

fn plot_error<E: std::fmt::Display>(error: E) -> anyhow::Error {
    anyhow::anyhow!("drawing the curve: {error}")
}
