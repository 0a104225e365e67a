//! The Procgen job of `headstart bench train --procgen GAME`: PPO only on GAME (200 training
//! levels, easy), ours as `headstart train` on the game's PPO config (`configs/ppo-ninja.toml`, `configs/ppo-climber.toml`) with `--procgen-actors`
//! actor processes x `--procgen-envs` envs, torch as `benches/train_torch_procgen.py` with
//! the same number of envs in one vector env, both for the same whole updates of 16,384
//! frames. Our evaluator is off (`actors.eval_episodes=0`): the torch loop evaluates
//! nothing, and the paper's evaluates only every 10th update, so on a 2-core machine a
//! concurrent evaluator would take CPU from our side that the other side never spends.

use std::path::Path;

use anyhow::Context;
use clap::ValueEnum;
use serde_json::{Value, json};

use super::TrainBenchArgs;
use super::runs::{TorchJob, finish_pair, run_ours, run_torch};
use crate::cmd::bad_input;
use crate::config::RunConfig;

/// The Procgen games with a PPO-only config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ProcgenGame {
    Ninja,
    Climber,
}

impl ProcgenGame {
    pub fn name(self) -> &'static str {
        match self {
            ProcgenGame::Ninja => "ninja",
            ProcgenGame::Climber => "climber",
        }
    }

    /// The PPO-only config our side runs (the bench overrides actors, frames, evaluator).
    fn config(self) -> &'static str {
        match self {
            ProcgenGame::Ninja => include_str!("../../../configs/ppo-ninja.toml"),
            ProcgenGame::Climber => include_str!("../../../configs/ppo-climber.toml"),
        }
    }

    /// The config's frames per update (16,384 in both: Table A).
    fn steps_per_update(self) -> u64 {
        let config = RunConfig::parse(self.config())
            .unwrap_or_else(|e| panic!("the bundled ppo-{}.toml: {e}", self.name()));
        config.learner.steps_per_update as u64
    }
}

/// `--procgen-frames` rounded up to whole updates.
pub(super) fn total_frames(args: &TrainBenchArgs, game: ProcgenGame) -> u64 {
    let per_update = game.steps_per_update();
    args.procgen_frames.div_ceil(per_update) * per_update
}

/// Our run's overrides of the game's PPO config (`configs/ppo-ninja.toml`, `configs/ppo-climber.toml`).
pub(super) fn overrides(args: &TrainBenchArgs, game: ProcgenGame) -> Vec<String> {
    vec![
        format!("learner.total_frames={}", total_frames(args, game)),
        format!("actors.count={}", args.procgen_actors),
        format!("actors.envs={}", args.procgen_envs),
        "actors.eval_episodes=0".to_owned(),
    ]
}

/// The torch loop's own arguments (`run_torch` adds `--threads` and `--run-dir`).
pub(super) fn torch_argv(args: &TrainBenchArgs, game: ProcgenGame) -> Vec<String> {
    vec![
        "--game".to_owned(),
        game.name().to_owned(),
        "--frames".to_owned(),
        total_frames(args, game).to_string(),
        "--envs".to_owned(),
        (args.procgen_actors * args.procgen_envs).to_string(),
    ]
}

/// torch's threads: both cores unless `--torch-threads` says otherwise.
pub(super) fn torch_threads(args: &TrainBenchArgs) -> usize {
    args.torch_threads.unwrap_or(2)
}

/// The labels of the pair's rows (no target return: Procgen rows report none).
fn labels(game: ProcgenGame, actors: usize, envs: usize) -> Value {
    json!({
        "task": format!("procgen:{}", game.name()),
        "mode": "ppo",
        "actors": actors,
        "envs": envs,
        "target_return": null,
    })
}

pub(super) fn check(args: &TrainBenchArgs) -> anyhow::Result<()> {
    let game = args.procgen.expect("the Procgen job");
    if args.procgen_frames == 0 {
        return Err(bad_input("--procgen-frames must be at least 1"));
    }
    if args.procgen_actors == 0 || args.procgen_envs == 0 {
        return Err(bad_input(
            "--procgen-actors and --procgen-envs must be at least 1",
        ));
    }
    let per_update = game.steps_per_update();
    let slots = (args.procgen_actors * args.procgen_envs) as u64;
    if !per_update.is_multiple_of(slots) {
        return Err(bad_input(format!(
            "--procgen-actors {} x --procgen-envs {}: must divide the {per_update} steps of an update",
            args.procgen_actors, args.procgen_envs
        )));
    }
    Ok(())
}

/// One round: ours, then torch, then the pair's ratio and charts.
pub(super) fn round(
    exe: &Path,
    args: &TrainBenchArgs,
    game: ProcgenGame,
    rows: &mut Vec<Value>,
    ratios: &mut Vec<Value>,
    curves: &mut Vec<String>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let config = args.out.join(format!("ppo-{}.toml", game.name()));
    std::fs::write(&config, game.config())
        .with_context(|| format!("writing {}", config.display()))?;
    let (actors, envs) = (args.procgen_actors, args.procgen_envs);
    let ours = run_ours(
        exe,
        args,
        &format!("procgen-{}-a{actors}", game.name()),
        Some(&config),
        &overrides(args, game),
        labels(game, actors, envs),
    )?;
    let torch_name = format!("torch-procgen-{}", game.name());
    let torch = (!args.skip_torch)
        .then(|| {
            run_torch(
                args,
                TorchJob {
                    name: &torch_name,
                    script: &args.procgen_script,
                    argv: torch_argv(args, game),
                    threads: torch_threads(args),
                    labels: labels(game, 1, actors * envs),
                },
            )
        })
        .transpose()?;
    if let Some(torch) = &torch {
        rows.push(torch.row.clone());
    }
    let legend = format!("torch loop ({} envs)", actors * envs);
    finish_pair(
        args,
        &format!(
            "Procgen {} PPO only, {actors} actor(s) x {envs} envs",
            game.name()
        ),
        &format!("procgen-{}", game.name()),
        ours,
        torch.as_ref(),
        &legend,
        rows,
        ratios,
        curves,
    )
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: TrainBenchArgs,
    }

    fn parse(flags: &[&str]) -> TrainBenchArgs {
        Cli::try_parse_from(std::iter::once("bench-train").chain(flags.iter().copied()))
            .expect("valid flags")
            .args
    }

    #[test]
    fn the_default_procgen_job_is_two_updates_on_two_actors_of_32_envs() {
        let args = parse(&["--procgen", "ninja"]);
        let game = args.procgen.unwrap();
        assert_eq!(game, ProcgenGame::Ninja);
        assert_eq!(
            overrides(&args, game),
            [
                "learner.total_frames=32768",
                "actors.count=2",
                "actors.envs=32",
                "actors.eval_episodes=0"
            ]
        );
        assert_eq!(
            torch_argv(&args, game),
            ["--game", "ninja", "--frames", "32768", "--envs", "64"]
        );
        assert_eq!(torch_threads(&args), 2);
        check(&args).unwrap();
    }

    #[test]
    fn frames_round_up_to_whole_updates_on_both_sides() {
        let args = parse(&[
            "--procgen",
            "climber",
            "--procgen-frames",
            "16385",
            "--procgen-actors",
            "1",
            "--procgen-envs",
            "16",
            "--torch-threads",
            "1",
        ]);
        let game = args.procgen.unwrap();
        assert_eq!(overrides(&args, game)[0], "learner.total_frames=32768");
        assert_eq!(
            torch_argv(&args, game),
            ["--game", "climber", "--frames", "32768", "--envs", "16"]
        );
        assert_eq!(torch_threads(&args), 1);
    }

    #[test]
    fn an_env_split_that_does_not_divide_an_update_is_refused_by_name() {
        let args = parse(&["--procgen", "ninja", "--procgen-actors", "3"]);
        let err = check(&args).unwrap_err().to_string();
        assert!(
            err.contains("--procgen-actors 3 x --procgen-envs 32"),
            "{err}"
        );
        assert!(err.contains("16384"), "{err}");
        let args = parse(&["--procgen", "ninja", "--procgen-frames", "0"]);
        assert!(check(&args).is_err());
    }

    #[test]
    fn an_unknown_game_is_a_usage_error() {
        let err = Cli::try_parse_from(["bench-train", "--procgen", "coinrun"])
            .err()
            .expect("coinrun has no PPO config");
        assert!(err.to_string().contains("coinrun"), "{err}");
    }

    #[test]
    fn the_overrides_resolve_to_64_envs_of_256_steps_without_an_evaluator() {
        let dir = std::env::temp_dir().join(format!(
            "headstart-bench-train-procgen-{}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        for game in [ProcgenGame::Ninja, ProcgenGame::Climber] {
            let args = parse(&["--procgen", game.name()]);
            let path = dir.join(format!("ppo-{}.toml", game.name()));
            std::fs::write(&path, game.config()).unwrap();
            // What `headstart train CONFIG OVERRIDES` resolves.
            let mut inputs = vec![path.display().to_string()];
            inputs.extend(overrides(&args, game));
            let (config, from_file) = crate::cmd::train_service::resolve::load(&inputs).unwrap();
            assert!(from_file);
            assert_eq!(config.env.task, format!("procgen:{}", game.name()));
            assert!(!config.learner.concurrent, "PPO only");
            assert_eq!(config.learner.total_frames, 32_768);
            assert_eq!((config.actors.count, config.actors.envs), (2, 32));
            assert_eq!(config.actors.eval_episodes, 0);
            let slots = config.actors.count * config.actors.envs;
            assert_eq!(config.learner.steps_per_update / slots, 256);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
