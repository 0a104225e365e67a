//! `headstart eval RUN_DIR|FILE`: plays a trained policy on a level range and prints its
//! mean and spread of return, success rate, mean episode length and per-level results.
//!
//! What it reads: a run folder of `headstart train` (`checkpoints/latest.safetensors`, in
//! service mode and `--serial` alike), a checkpoint file of either mode, or published weights (`headstart_policy::encode_weights`). A run folder's
//! `config.toml` (a service run's resolved config; also found for a checkpoint inside a run's
//! `checkpoints/` folder) gives the defaults of `--task`, `--rng`, `--action-order`,
//! `--max-steps`, `--distribution-mode` and `--levels` (its `env.train_levels`).
//!
//! Which levels: episode `i` plays level `A + (i mod (B - A))` of `--levels A..B`, so
//! `--episodes` >= B - A plays every level (evenly when it is a multiple), and fewer play the
//! first levels of the range. Each episode has a fixed level (MiniGrid: that seed; Procgen:
//! `start_level` = the level with `num_levels` = 1) and its own action generator (from
//! `--seed` and the episode index), so the output is the same run to run.
//!
//! The same core ([`PretrainEval`]) gives the BC-only numbers after pre-training (the
//! paper's dashed "BC only" lines): the learner role and `train --serial` write them to
//! `metrics.jsonl` as one `{"event": "pretrain_eval", ...}` row before the first update's.

mod pretrain;
mod report;
mod settings;
mod source;
#[cfg(test)]
mod tests;

use std::path::PathBuf;

use clap::Args;
use headstart_actor::{ActionChoice, spread_levels};
use headstart_envs::minigrid::SeedRange;
use headstart_policy::ModelSpec;
use serde_json::{Value, json};

use super::bad_input;
use report::Report;
use source::{load_policy, locate};

pub use pretrain::{PretrainEval, learner_policy};
pub use settings::{EnvFlags, EnvSettings};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A run folder of `headstart train` (service or --serial), a checkpoint file of either
    /// kind, or a published weights file.
    pub source: PathBuf,
    /// MiniGrid task id or alias (`O1Dlhb`), or `procgen:<game>` (default: the run config's
    /// env.task; needed when there is no config, e.g. a --serial run).
    #[arg(long)]
    pub task: Option<String>,
    /// Levels `A..B` (seeds A to B-1), or `train` / `test` for the run config's
    /// env.train_levels / env.test_levels (default: train). Episode i plays level
    /// A + (i mod (B-A)): --episodes >= B-A visits every level.
    #[arg(long)]
    pub levels: Option<String>,
    /// Episodes in all, spread over the levels as above.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Seeds the action sampling (episode i draws from its own stream of this seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Take the most likely action instead of sampling (the paper evaluates the stochastic
    /// policy, the default).
    #[arg(long)]
    pub greedy: bool,
    /// Print one JSON object instead of the summary and table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub env: EnvFlags,
}

/// Parses `A..B` into seeds A to B-1 (bad input naming `flag` unless A < B).
fn parse_range(flag: &str, text: &str) -> anyhow::Result<SeedRange> {
    super::parse_levels(flag, text)
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    if args.episodes == 0 {
        return Err(bad_input("--episodes must be at least 1"));
    }
    let source = locate(&args.source)?;
    let env_config = source.config.as_ref().map(|(_, c)| &c.env);
    let Some(task) = args
        .task
        .clone()
        .or_else(|| env_config.map(|e| e.task.clone()))
    else {
        return Err(bad_input(format!(
            "--task is needed: {} has no run config (config.toml) to take it from",
            args.source.display()
        )));
    };
    let pick = |given: &Option<String>, configured: Option<&Option<String>>| {
        given.clone().or_else(|| configured.and_then(Option::clone))
    };
    let env = EnvSettings::parse(
        &task,
        pick(&args.env.rng, env_config.map(|e| &e.rng)).as_deref(),
        pick(&args.env.action_order, env_config.map(|e| &e.action_order)).as_deref(),
        args.env.max_steps.or(env_config.and_then(|e| e.max_steps)),
        pick(
            &args.env.distribution_mode,
            env_config.map(|e| &e.distribution_mode),
        )
        .as_deref(),
    )?;
    let no_config = || {
        bad_input(format!(
            "--levels: {} has no run config (config.toml) to take the levels from; give A..B",
            args.source.display()
        ))
    };
    let levels = match args.levels.as_deref() {
        None | Some("train") => env_config
            .ok_or_else(no_config)?
            .train_levels
            .range()
            .map_err(bad_input)?,
        Some("test") => {
            let (path, config) = source.config.as_ref().ok_or_else(no_config)?;
            config
                .env
                .test_levels
                .ok_or_else(|| {
                    bad_input(format!(
                        "--levels test: {} sets no env.test_levels",
                        path.display()
                    ))
                })?
                .range()
                .map_err(bad_input)?
        }
        Some(text) => parse_range("--levels", text)?,
    };
    let policy = load_policy(&source.file)?;
    if matches!(policy.spec(), ModelSpec::MinigridMlp { .. }) {
        super::default_to_one_math_thread();
    }
    let shown = source.file.display().to_string();
    env.check_fits(&policy, &shown)?;
    let choice = if args.greedy {
        ActionChoice::Greedy
    } else {
        ActionChoice::Sampled
    };
    let episodes = env.play(
        &policy,
        &spread_levels(levels, args.episodes),
        args.seed,
        choice,
    )?;
    let report = Report::of(policy.version(), &episodes);
    if args.json {
        let per_level: Vec<Value> = report
            .per_level
            .iter()
            .map(|&(level, n, ret, success)| {
                json!({"level": level, "episodes": n, "mean_return": ret, "success_rate": success})
            })
            .collect();
        println!(
            "{}",
            json!({
                "source": shown,
                "policy_version": policy.version(),
                "task": env.task(),
                "levels": [levels.start, levels.end()],
                "episodes": report.summary.episodes,
                "seed": args.seed,
                "greedy": args.greedy,
                "mean_return": report.summary.mean_return,
                "std_return": report.std_return,
                "success_rate": report.summary.success_rate,
                "mean_length": report.summary.mean_length,
                "per_level": per_level,
            })
        );
        return Ok(());
    }
    let s = &report.summary;
    println!(
        "{shown} (policy version {}) on {} levels {}..{}: {} episodes, {} actions, seed {}",
        policy.version(),
        env.task(),
        levels.start,
        levels.end(),
        s.episodes,
        if args.greedy { "greedy" } else { "sampled" },
        args.seed
    );
    println!(
        "return {:.4} ± {:.4} (std) | success rate {:.4} | mean length {:.1}",
        s.mean_return, report.std_return, s.success_rate, s.mean_length
    );
    println!(
        "{:>12} {:>9} {:>12} {:>9}",
        "level", "episodes", "mean_return", "success"
    );
    for (level, n, ret, success) in &report.per_level {
        println!("{level:>12} {n:>9} {ret:>12.4} {success:>9.3}");
    }
    Ok(())
}
