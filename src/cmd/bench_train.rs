//! `headstart bench train`: end-to-end training throughput, side by side in one invocation
//! with `benches/train_torch.py` (the paper's loop in PyTorch, 1 env):
//!
//! - the default job (`headstart train`, O1Dlhb, bundled bot demos, 3,000 BC pre-training
//!   steps, concurrent BC 5 x 256, 2 actors x 8 envs) for `--frames`, recording when
//!   return_mean100 first reaches `--target-return`;
//! - PPO only on MN12S10 (`configs/ppo-mn12s10.toml`) with each of `--actors` actor
//!   counts x `--envs` envs, for `--frames`;
//! - the PyTorch loop on the same two tasks for `--torch-frames` (it is ~20x slower);
//! - or, with `--procgen GAME`, only the Procgen job instead (`procgen.rs`): `headstart
//!   train` on the game's PPO config (`configs/ppo-ninja.toml`, `configs/ppo-climber.toml`)
//!   with 2 actors x 32 envs against
//!   `benches/train_torch_procgen.py` with the same 64 envs in one vector env, both for
//!   `--procgen-frames`.
//!
//! Each run is a real `headstart train` process tree (or a Python process) with its own run
//! folder under `--out`; curves of ours against torch go to `--out/curves-*.png`. Prints one
//! JSON object with every row and the ratios. fps is measured over the online phase (first
//! to last update row), so start-up and BC pre-training do not count; `e2e_fps` includes them.

mod procgen;
mod runs;
mod stats;
pub(crate) use stats::load_average;

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use serde_json::{Value, json};

use super::{bad_input, progress};
use procgen::ProcgenGame;
use runs::{TorchJob, finish_pair, run_ours, run_torch};
use stats::summarize;

/// The PPO-only MN12S10 config (the paper's 1-env config; the bench overrides the actors).
const PPO_MN12S10: &str = include_str!("../../configs/ppo-mn12s10.toml");
/// The demos the default job and its torch counterpart load.
const DEFAULT_DEMOS: &str = "data/O1Dlhb_bot.safetensors";
/// Frames per PPO update in every run (Table A, MiniGrid).
const STEPS_PER_UPDATE: u64 = 2048;

#[derive(Args, Debug, Clone)]
pub struct TrainBenchArgs {
    /// Print JSON (the only output format; accepted for symmetry with the other benches).
    #[arg(long)]
    pub json: bool,
    /// Frames per run of ours.
    #[arg(long, default_value_t = 204_800)]
    pub frames: u64,
    /// Actor counts for the PPO-only MN12S10 runs (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub actors: Vec<usize>,
    /// Envs per actor in the MN12S10 runs.
    #[arg(long, default_value_t = 8)]
    pub envs: usize,
    /// BC pre-training steps of the default job (and of its torch counterpart).
    #[arg(long, default_value_t = 3000)]
    pub pretrain_steps: usize,
    /// return_mean100 whose first crossing is reported as time_to_target_s.
    #[arg(long, default_value_t = 0.8)]
    pub target_return: f64,
    /// Python with torch, minigrid and safetensors (`benches/learner_setup.sh`).
    #[arg(long, default_value = ".venv-bench/bin/python")]
    pub torch_python: PathBuf,
    /// The PyTorch loop.
    #[arg(long, default_value = "benches/train_torch.py")]
    pub torch_script: PathBuf,
    /// Frames per torch run.
    #[arg(long, default_value_t = 40_960)]
    pub torch_frames: u64,
    /// Run only our side.
    #[arg(long)]
    pub skip_torch: bool,
    /// Skip the default job (O1Dlhb) rows.
    #[arg(long)]
    pub skip_default: bool,
    /// Folder for the run folders and curves.
    #[arg(long, default_value = "runs/bench-train")]
    pub out: PathBuf,
    /// Run everything this many times, alternating ours and torch (`--out/round-K/` each);
    /// `summary` gives the medians over rounds, since one run of either side is noisy.
    #[arg(long, default_value_t = 1)]
    pub rounds: usize,
    /// torch's threads in the PyTorch loop [default: 1 for MiniGrid (its minibatches are
    /// small), 2 for Procgen (both cores, as our learner)].
    #[arg(long)]
    pub torch_threads: Option<usize>,
    /// Run the Procgen job instead of the MiniGrid ones: PPO only on GAME (200 training
    /// levels, easy), its PPO config (`configs/ppo-ninja.toml`, `configs/ppo-climber.toml`)
    /// against `--procgen-script`.
    #[arg(long, value_name = "GAME")]
    pub procgen: Option<ProcgenGame>,
    /// Frames per Procgen run, both sides (rounded up to whole 16,384-frame updates).
    #[arg(long, default_value_t = 32_768)]
    pub procgen_frames: u64,
    /// Actor processes of our Procgen run.
    #[arg(long, default_value_t = 2)]
    pub procgen_actors: usize,
    /// Envs per actor of our Procgen run; the torch loop steps actors x envs in one vector env.
    #[arg(long, default_value_t = 32)]
    pub procgen_envs: usize,
    /// The PyTorch Procgen loop.
    #[arg(long, default_value = "benches/train_torch_procgen.py")]
    pub procgen_script: PathBuf,
}

pub fn bench(args: TrainBenchArgs) -> anyhow::Result<()> {
    check(&args)?;
    let load_before = load_average();
    let exe = std::env::current_exe().context("locating this executable")?;
    let mut rows = Vec::new();
    let mut ratios = Vec::new();
    let mut curves = Vec::new();
    // Processes per round: ours and torch on the default job, torch MN12S10 once, ours per
    // actor count; or ours and torch on Procgen.
    let torch = usize::from(!args.skip_torch);
    let per_round = match args.procgen {
        Some(_) => 1 + torch,
        None => usize::from(!args.skip_default) * (1 + torch) + torch + args.actors.len(),
    };
    let _bar = progress::start("bench train", (per_round * args.rounds) as u64, "runs");
    for round in 0..args.rounds {
        let out = if args.rounds == 1 {
            args.out.clone()
        } else {
            args.out.join(format!("round-{round}"))
        };
        let round_args = TrainBenchArgs {
            out,
            ..args.clone()
        };
        let first_row = rows.len();
        let first_ratio = ratios.len();
        match args.procgen {
            Some(game) => {
                procgen::round(&exe, &round_args, game, &mut rows, &mut ratios, &mut curves)?
            }
            None => one_round(&exe, &round_args, &mut rows, &mut ratios, &mut curves)?,
        }
        for item in rows[first_row..]
            .iter_mut()
            .chain(&mut ratios[first_ratio..])
        {
            item["round"] = round.into();
        }
    }

    let out = json!({
        "bench": "train",
        "job": args.procgen.map_or("minigrid".to_owned(), |g| format!("procgen:{}", g.name())),
        "load_average_before": load_before,
        "load_average_after": load_average(),
        "cores": std::thread::available_parallelism().map(|n| n.get()).ok(),
        // Inherited by every role; the learner's candle threads depend on it.
        "rayon_num_threads": std::env::var("RAYON_NUM_THREADS").ok(),
        "rounds": args.rounds,
        "rows": rows,
        "ratios": ratios,
        "summary": summarize(&ratios),
        "curves": curves,
    });
    println!("{out}");
    Ok(())
}

/// One round: the default job and its torch counterpart, then torch MN12S10 and ours with
/// each actor count.
fn one_round(
    exe: &Path,
    args: &TrainBenchArgs,
    rows: &mut Vec<Value>,
    ratios: &mut Vec<Value>,
    curves: &mut Vec<String>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    if !args.skip_default {
        let ours = run_ours(
            exe,
            args,
            "default-o1dlhb",
            None,
            &[
                format!("learner.total_frames={}", args.frames),
                format!("learner.pretrain_steps={}", args.pretrain_steps),
            ],
            json!({"task": "O1Dlhb", "mode": "default", "actors": 2, "envs": 8,
                   "target_return": args.target_return}),
        )?;
        let torch = (!args.skip_torch)
            .then(|| {
                let mut extra = vec![
                    "--demos".to_owned(),
                    DEFAULT_DEMOS.to_owned(),
                    "--pretrain-steps".to_owned(),
                    args.pretrain_steps.to_string(),
                ];
                extra.extend(["--target-return".into(), args.target_return.to_string()]);
                run_torch(
                    args,
                    minigrid_torch_job(args, "torch-o1dlhb", "O1Dlhb", "default", extra),
                )
            })
            .transpose()?;
        if let Some(torch) = &torch {
            rows.push(torch.row.clone());
        }
        finish_pair(
            args,
            "O1Dlhb default job",
            "o1dlhb",
            ours,
            torch.as_ref(),
            MINIGRID_TORCH_LEGEND,
            rows,
            ratios,
            curves,
        )?;
    }

    let config = args.out.join("ppo-mn12s10.toml");
    std::fs::write(&config, PPO_MN12S10)
        .with_context(|| format!("writing {}", config.display()))?;
    let torch_mn = (!args.skip_torch)
        .then(|| {
            let job = minigrid_torch_job(
                args,
                "torch-mn12s10-ppo",
                "MN12S10",
                "ppo",
                vec!["--ppo-only".into()],
            );
            run_torch(args, job)
        })
        .transpose()?;
    if let Some(torch) = &torch_mn {
        rows.push(torch.row.clone());
    }
    let total = args.frames.div_ceil(STEPS_PER_UPDATE) * STEPS_PER_UPDATE;
    for &count in &args.actors {
        let ours = run_ours(
            exe,
            args,
            &format!("ppo-mn12s10-a{count}"),
            Some(&config),
            &[
                format!("learner.total_frames={total}"),
                format!("actors.count={count}"),
                format!("actors.envs={}", args.envs),
            ],
            json!({"task": "MN12S10", "mode": "ppo", "actors": count, "envs": args.envs,
                   "target_return": args.target_return}),
        )?;
        finish_pair(
            args,
            &format!("MN12S10 PPO only, {count} actor(s) x {} envs", args.envs),
            &format!("mn12s10-a{count}"),
            ours,
            torch_mn.as_ref(),
            MINIGRID_TORCH_LEGEND,
            rows,
            ratios,
            curves,
        )?;
    }

    Ok(())
}

/// The MiniGrid loop's legend in the charts.
const MINIGRID_TORCH_LEGEND: &str = "torch loop (1 env)";

/// `benches/train_torch.py --task T --frames N EXTRA` (1 env), one thread unless
/// `--torch-threads` says otherwise.
fn minigrid_torch_job<'a>(
    args: &'a TrainBenchArgs,
    name: &'a str,
    task: &str,
    mode: &str,
    extra: Vec<String>,
) -> TorchJob<'a> {
    let mut argv = vec![
        "--task".to_owned(),
        task.to_owned(),
        "--frames".to_owned(),
        args.torch_frames.to_string(),
    ];
    argv.extend(extra);
    TorchJob {
        name,
        script: &args.torch_script,
        argv,
        threads: args.torch_threads.unwrap_or(1),
        labels: json!({"task": task, "mode": mode, "actors": 1, "envs": 1,
                       "target_return": args.target_return}),
    }
}

fn check(args: &TrainBenchArgs) -> anyhow::Result<()> {
    if args.rounds == 0 {
        return Err(bad_input("--rounds must be at least 1"));
    }
    if args.torch_threads == Some(0) {
        return Err(bad_input("--torch-threads must be at least 1"));
    }
    if args.procgen.is_some() {
        // The MiniGrid flags do not apply; the Procgen job has its own.
        procgen::check(args)?;
        return check_torch_files(args, &args.procgen_script, "--procgen-script");
    }
    if args.frames == 0 || args.torch_frames == 0 {
        return Err(bad_input("--frames and --torch-frames must be at least 1"));
    }
    if args.actors.is_empty() || args.actors.contains(&0) {
        return Err(bad_input("--actors: give actor counts of at least 1"));
    }
    if args.envs == 0 {
        return Err(bad_input("--envs must be at least 1"));
    }
    for &count in &args.actors {
        if !2048usize.is_multiple_of(count * args.envs) {
            return Err(bad_input(format!(
                "--actors {count} x --envs {}: must divide the 2048 steps of an update",
                args.envs
            )));
        }
    }
    if !args.target_return.is_finite() {
        return Err(bad_input("--target-return must be finite"));
    }
    if !args.skip_default && !Path::new(DEFAULT_DEMOS).is_file() {
        return Err(bad_input(format!(
            "{DEFAULT_DEMOS}: not found (run from the repository root, or pass --skip-default)"
        )));
    }
    check_torch_files(args, &args.torch_script, "--torch-script")
}

/// Unless `--skip-torch`: the Python and the torch loop `script` (given by `flag`) exist.
fn check_torch_files(args: &TrainBenchArgs, script: &Path, flag: &str) -> anyhow::Result<()> {
    if args.skip_torch {
        return Ok(());
    }
    if !args.torch_python.is_file() {
        return Err(bad_input(format!(
            "--torch-python {}: not found (benches/learner_setup.sh creates it; or --skip-torch)",
            args.torch_python.display()
        )));
    }
    if !script.is_file() {
        return Err(bad_input(format!(
            "{flag} {}: not found (run from the repository root)",
            script.display()
        )));
    }
    Ok(())
}
