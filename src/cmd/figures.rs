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

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::prelude::*;
use serde_json::{Value, json};

use super::bad_input;
use super::plot::PALETTE;

/// One of the paper's figures: which configs it compares, the threshold its text quotes.
pub struct Figure {
    pub name: &'static str,
    pub title: &'static str,
    /// (config name, legend label).
    pub lines: &'static [(&'static str, &'static str)],
    /// The return the paper's text times ("return 0.8 after ~0.6M frames").
    pub threshold: f64,
}

/// The paper's MiniGrid figures, in its order.
pub const FIGURES: &[Figure] = &[
    Figure {
        name: "ppo-only",
        title: "PPO without demonstrations",
        lines: &[
            ("ppo-o1dlhb", "O1Dlhb"),
            ("ppo-o2dlh", "O2Dlh"),
            ("ppo-mn7s8", "MN7S8"),
            ("ppo-mn12s10", "MN12S10"),
        ],
        threshold: 0.5,
    },
    Figure {
        name: "pretrain3k-o1dlhb",
        title: "O1Dlhb: 3k BC steps, then PPO",
        lines: &[
            ("pretrain3k-o1dlhb-90", "90% buffer"),
            ("pretrain3k-o1dlhb-60", "60% buffer"),
            ("pretrain3k-o1dlhb-10", "10% buffer"),
            ("ppo-o1dlhb", "PPO only"),
        ],
        threshold: 0.8,
    },
    Figure {
        name: "pretrain3k-mn12s10",
        title: "MN12S10: 3k BC steps, then PPO",
        lines: &[
            ("pretrain3k-mn12s10-90", "90% buffer"),
            ("pretrain3k-mn12s10-60", "60% buffer"),
            ("pretrain3k-mn12s10-10", "10% buffer"),
            ("ppo-mn12s10", "PPO only"),
        ],
        threshold: 0.5,
    },
    Figure {
        name: "pretrain10k-o1dlhb",
        title: "O1Dlhb: 10k BC steps, then PPO",
        lines: &[
            ("pretrain10k-o1dlhb-90", "90% buffer"),
            ("pretrain10k-o1dlhb-60", "60% buffer"),
            ("pretrain10k-o1dlhb-10", "10% buffer"),
            ("ppo-o1dlhb", "PPO only"),
        ],
        threshold: 0.8,
    },
    Figure {
        name: "pretrain10k-mn12s10",
        title: "MN12S10: 10k BC steps, then PPO",
        lines: &[
            ("pretrain10k-mn12s10-90", "90% buffer"),
            ("pretrain10k-mn12s10-60", "60% buffer"),
            ("pretrain10k-mn12s10-10", "10% buffer"),
            ("ppo-mn12s10", "PPO only"),
        ],
        threshold: 0.5,
    },
    Figure {
        name: "pretrain-mn12s10-tmax480",
        title: "MN12S10 10% buffer: 10k BC steps, t_max 480 vs default",
        lines: &[
            ("pretrain10k-mn12s10-10-tmax480", "t_max 480"),
            ("pretrain10k-mn12s10-10", "default t_max"),
        ],
        threshold: 0.5,
    },
    Figure {
        name: "concurrent-o1dlhb",
        title: "O1Dlhb: concurrent IL (BC beside PPO)",
        lines: &[
            ("concurrent-o1dlhb-90", "90% buffer"),
            ("concurrent-o1dlhb-60", "60% buffer"),
            ("concurrent-o1dlhb-10", "10% buffer"),
            ("ppo-o1dlhb", "PPO only"),
        ],
        threshold: 0.8,
    },
    Figure {
        name: "concurrent-mn12s10",
        title: "MN12S10: concurrent IL (BC beside PPO)",
        lines: &[
            ("concurrent-mn12s10-90", "90% buffer"),
            ("concurrent-mn12s10-60", "60% buffer"),
            ("concurrent-mn12s10-10", "10% buffer"),
            ("ppo-mn12s10", "PPO only"),
        ],
        threshold: 0.5,
    },
    Figure {
        name: "both-o1dlhb",
        title: "O1Dlhb: 3k BC steps, then PPO with concurrent IL",
        lines: &[
            ("both-o1dlhb-90", "90% buffer"),
            ("both-o1dlhb-60", "60% buffer"),
            ("both-o1dlhb-10", "10% buffer"),
            ("ppo-o1dlhb", "PPO only"),
        ],
        threshold: 0.8,
    },
    Figure {
        name: "both-mn12s10",
        title: "MN12S10: 3k BC steps, then PPO with concurrent IL",
        lines: &[
            ("both-mn12s10-90", "90% buffer"),
            ("both-mn12s10-60", "60% buffer"),
            ("both-mn12s10-10", "10% buffer"),
            ("ppo-mn12s10", "PPO only"),
        ],
        threshold: 0.5,
    },
    Figure {
        name: "lowdata-pretrain-o1dlhb",
        title: "O1Dlhb 90%: pre-training on 1-20 trajectories",
        lines: &[
            ("lowdata-pretrain-o1dlhb-90-1traj", "1 level"),
            ("lowdata-pretrain-o1dlhb-90-2traj", "2 levels"),
            ("lowdata-pretrain-o1dlhb-90-5traj", "5 levels"),
            ("lowdata-pretrain-o1dlhb-90-10traj", "10 levels"),
            ("lowdata-pretrain-o1dlhb-90-20traj", "20 levels"),
        ],
        threshold: 0.8,
    },
    Figure {
        name: "lowdata-pretrain-mn12s10",
        title: "MN12S10: pre-training on 2-20 trajectories",
        lines: &[
            ("lowdata-pretrain-mn12s10-90-2traj", "90%, 2 levels"),
            ("lowdata-pretrain-mn12s10-90-5traj", "90%, 5 levels"),
            ("lowdata-pretrain-mn12s10-90-10traj", "90%, 10 levels"),
            ("lowdata-pretrain-mn12s10-90-20traj", "90%, 20 levels"),
            ("lowdata-pretrain-mn12s10-60-5traj", "60%, 5 levels"),
        ],
        threshold: 0.5,
    },
    Figure {
        name: "lowdata-concurrent-filled",
        title: "Concurrent IL on 1-2 trajectories: table filled vs almost empty",
        lines: &[
            (
                "lowdata-concurrent-o1dlhb-10-1traj-filled",
                "O1Dlhb 10% 1 traj, filled",
            ),
            (
                "lowdata-concurrent-o1dlhb-10-1traj-almostempty",
                "O1Dlhb 10% 1 traj, almost empty",
            ),
            (
                "lowdata-concurrent-mn12s10-10-2traj-filled",
                "MN12S10 10% 2 traj, filled",
            ),
            (
                "lowdata-concurrent-mn12s10-10-2traj-almostempty",
                "MN12S10 10% 2 traj, almost empty",
            ),
            (
                "lowdata-concurrent-mn12s10-90-2traj-filled",
                "MN12S10 90% 2 traj, filled",
            ),
            (
                "lowdata-concurrent-mn12s10-90-2traj-almostempty",
                "MN12S10 90% 2 traj, almost empty",
            ),
        ],
        threshold: 0.5,
    },
];

/// One finished seed of one config.
struct SeedRun {
    seed: u64,
    /// (frames, return_mean100) of every row with a full window.
    curve: Vec<(u64, f64)>,
    /// The BC-only evaluation on the training levels, when the run pre-trained.
    bc_only: Option<f64>,
}

/// All finished seeds of one config in a sweep folder.
pub struct Group {
    pub config: String,
    seeds: Vec<SeedRun>,
}

impl Group {
    /// Reads `sweep/<config>/s*/`: the runs whose sweep marker says done.
    pub fn read(sweep: &Path, config: &str) -> anyhow::Result<Group> {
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
                seeds.push(read_seed(&run, marker["seed"].as_u64().unwrap_or(0))?);
            }
        }
        seeds.sort_by_key(|s| s.seed);
        Ok(Group {
            config: config.to_owned(),
            seeds,
        })
    }

    /// (frames, mean, sample std) at every frame count where all seeds have a full window.
    fn band(&self) -> Vec<(f64, f64, f64)> {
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

    /// The numbers a claim quotes: final return, BC-only return, frames to `threshold`.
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
fn read_seed(run: &Path, seed: u64) -> anyhow::Result<SeedRun> {
    let mut metrics = run.join("metrics.jsonl");
    let text = if metrics.is_file() {
        std::fs::read_to_string(&metrics)
            .with_context(|| format!("reading {}", metrics.display()))?
    } else {
        metrics = run.join(super::sweep::CURVE_FILE);
        let file = std::fs::File::open(&metrics).with_context(|| {
            format!(
                "{}: neither metrics.jsonl nor {}",
                run.display(),
                super::sweep::CURVE_FILE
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
        if let (Some(frames), Some(ret)) = (row["frames"].as_u64(), row["return_mean100"].as_f64())
        {
            curve.push((frames, ret));
        }
    }
    Ok(SeedRun {
        seed,
        curve,
        bc_only,
    })
}

/// Mean and sample standard deviation (n - 1; 0 for one value).
fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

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
            let group = Group::read(sweep, config)?;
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
        draw(&groups, figure.title, &path)?;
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
        let group = Group::read(sweep, &config)?;
        if group.seeds.is_empty() {
            continue;
        }
        let threshold = FIGURES
            .iter()
            .find(|f| f.lines.iter().any(|l| l.0 == config))
            .map(|f| f.threshold)
            .unwrap_or(0.5);
        out.push(group.summary(threshold));
    }
    Ok(out)
}

/// Mean lines with +- std bands and dashed BC-only levels, one colour per config.
fn draw(groups: &[(Group, &str)], title: &str, path: &Path) -> anyhow::Result<()> {
    let bands: Vec<Vec<(f64, f64, f64)>> = groups.iter().map(|(g, _)| g.band()).collect();
    let max_x = bands
        .iter()
        .flat_map(|b| b.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let root = BitMapBackend::new(path, (900, 540)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..max_x / 1e6, 0.0..1.0)
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("frames (millions)")
        .y_desc("return, last 100 episodes (mean +- std over seeds)")
        .draw()
        .map_err(plot_error)?;
    for (i, ((group, label), band)) in groups.iter().zip(&bands).enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let thin = thin_out(band, 600);
        let mut outline: Vec<(f64, f64)> = thin
            .iter()
            .map(|p| (p.0 / 1e6, (p.1 + p.2).min(1.0)))
            .collect();
        outline.extend(thin.iter().rev().map(|p| (p.0 / 1e6, (p.1 - p.2).max(0.0))));
        if outline.len() > 2 {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(0.18).filled(),
                )))
                .map_err(plot_error)?;
        }
        let legend = format!("{label} (n={})", group.seeds.len());
        chart
            .draw_series(LineSeries::new(
                thin.iter().map(|p| (p.0 / 1e6, p.1)),
                colour.stroke_width(2),
            ))
            .map_err(plot_error)?
            .label(legend)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        let bc_only: Vec<f64> = group.seeds.iter().filter_map(|s| s.bc_only).collect();
        if !bc_only.is_empty() {
            let (level, _) = mean_std(&bc_only);
            chart
                .draw_series(DashedLineSeries::new(
                    [(0.0, level), (max_x / 1e6, level)],
                    8,
                    6,
                    colour.stroke_width(1),
                ))
                .map_err(plot_error)?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

/// At most about `max` points, evenly strided, the last one kept: a 10M-frame run has 4,883
/// rows, more than a 900-pixel chart can show.
fn thin_out(band: &[(f64, f64, f64)], max: usize) -> Vec<(f64, f64, f64)> {
    let stride = band.len().div_ceil(max).max(1);
    let mut out: Vec<_> = band.iter().step_by(stride).copied().collect();
    if let Some(&last) = band.last()
        && out.last() != Some(&last)
    {
        out.push(last);
    }
    out
}

fn plot_error<E: std::fmt::Display>(error: E) -> anyhow::Error {
    anyhow::anyhow!("drawing the figure: {error}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_std() {
        let (mean, std) = mean_std(&[1.0, 2.0, 3.0]);
        assert_eq!(mean, 2.0);
        assert!((std - 1.0).abs() < 1e-12);
        assert_eq!(mean_std(&[0.5]), (0.5, 0.0));
    }

    #[test]
    fn every_figure_names_configs_that_exist() {
        for figure in FIGURES {
            for (config, _) in figure.lines {
                let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("configs")
                    .join(format!("{config}.toml"));
                assert!(
                    path.is_file(),
                    "{}: {} missing",
                    figure.name,
                    path.display()
                );
            }
        }
    }

    #[test]
    fn thinning_keeps_the_last_point() {
        let band: Vec<_> = (0..1000).map(|i| (i as f64, 0.0, 0.0)).collect();
        let thin = thin_out(&band, 300);
        assert!(thin.len() <= 335);
        assert_eq!(thin.last().unwrap().0, 999.0);
    }
}
