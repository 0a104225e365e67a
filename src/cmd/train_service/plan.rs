//! The command lines of a run's roles, from its config: the buffer server's TOML, the
//! learner, the rollout actors (global first slots `i x envs`, so the split of levels and
//! action streams is the same on every run) and an optional evaluator.

use std::fmt::Write;
use std::path::Path;

use headstart_buffer_server::config::TieBreak;

use crate::config::{Fill, Mode, Rank, RunConfig};

/// The buffer server's `--config` file.
pub fn server_toml(config: &RunConfig) -> String {
    let mut text = String::new();
    if let Some(demos) = config.table() {
        let mode = match demos.rank {
            Rank::Rapid => "rapid",
            Rank::Fifo => "fifo",
            Rank::OnePerLevel => "one-per-level",
        };
        let fill = match demos.fill {
            Fill::AlmostEmpty => "almost-empty",
            Fill::Replicate => "replicate",
        };
        let _ = writeln!(text, "[demos]");
        let _ = writeln!(text, "capacity = {}", demos.capacity);
        let _ = writeln!(text, "mode = \"{mode}\"");
        let _ = writeln!(text, "fill = \"{fill}\"");
        let _ = writeln!(text, "w0 = {:?}", demos.w0);
        let _ = writeln!(text, "w1 = {:?}", demos.w1);
        let _ = writeln!(text, "w2 = {:?}", demos.w2);
        let _ = writeln!(text, "row_truncation = {}", demos.row_truncation);
        let tie_break = match demos.tie_break {
            TieBreak::Newer => "newer",
            TieBreak::Longevity => "longevity",
        };
        let _ = writeln!(text, "tie_break = \"{tie_break}\"");
        let _ = writeln!(text, "seed = {}", config.actors.seed);
    }
    let mode = match config.actors.mode {
        Mode::Sync => "sync",
        Mode::Async => "async",
    };
    let _ = writeln!(text, "[rollouts]\nmode = \"{mode}\"");
    text
}

/// The buffer server's command line; `shm`: also bind that shared-memory uplink.
pub fn server_args(
    listen: &str,
    data_dir: &Path,
    config_file: &Path,
    shm: Option<&str>,
) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "buffer-server".into(),
        "--listen".into(),
        listen.into(),
        "--data-dir".into(),
        data_dir.display().to_string(),
        "--config".into(),
        config_file.display().to_string(),
    ];
    if let Some(name) = shm {
        args.extend(["--shm".into(), name.into()]);
    }
    args
}

pub fn submit_args(dataset: &Path, trajectories: Option<usize>, grpc: &str) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "demos".into(),
        "submit".into(),
        dataset.display().to_string(),
        "--server".into(),
        grpc.into(),
    ];
    if let Some(trajectories) = trajectories {
        args.push("--trajectories".into());
        args.push(trajectories.to_string());
    }
    args
}

pub fn learner_args(config: &RunConfig, grpc: &str) -> Vec<String> {
    let learner = &config.learner;
    let bc_batches = if learner.concurrent {
        learner.bc_batches
    } else {
        0
    };
    let mut args: Vec<String> = vec![
        "learner".into(),
        "--server".into(),
        grpc.into(),
        "--task".into(),
        config.env.task.clone(),
        "--steps-per-update".into(),
        learner.steps_per_update.to_string(),
        "--max-frames".into(),
        learner.total_frames.to_string(),
        "--seed".into(),
        learner.seed.to_string(),
        "--pretrain-steps".into(),
        learner.pretrain_steps.to_string(),
        "--bc-batches".into(),
        bc_batches.to_string(),
        "--bc-batch-size".into(),
        learner.bc_batch_size.to_string(),
    ];
    for (flag, value) in [
        ("--lr", learner.lr.map(|v| v.to_string())),
        ("--epochs", learner.epochs.map(|v| v.to_string())),
        ("--minibatches", learner.minibatches.map(|v| v.to_string())),
        ("--gamma", learner.gamma.map(|v| v.to_string())),
        ("--bebold", learner.bebold.map(|v| v.to_string())),
    ] {
        if let Some(value) = value {
            args.push(flag.into());
            args.push(value);
        }
    }
    // The BC-only evaluation after pre-training plays the run's env on its levels.
    let env = &config.env;
    let range = |levels: crate::config::Levels| {
        format!("{}..{}", levels.start, levels.start + levels.count)
    };
    args.extend([
        "--pretrain-eval-episodes".into(),
        learner.pretrain_eval_episodes.to_string(),
        "--train-levels".into(),
        range(env.train_levels),
    ]);
    for (flag, value) in [
        ("--test-levels", env.test_levels.map(range)),
        ("--rng", env.rng.clone()),
        ("--action-order", env.action_order.clone()),
        ("--max-steps", env.max_steps.map(|v| v.to_string())),
        ("--distribution-mode", env.distribution_mode.clone()),
    ] {
        if let Some(value) = value {
            args.push(flag.into());
            args.push(value);
        }
    }
    args
}

fn env_args(config: &RunConfig, args: &mut Vec<String>) {
    let env = &config.env;
    args.push("--task".into());
    args.push(env.task.clone());
    for (flag, value) in [("--rng", &env.rng), ("--action-order", &env.action_order)] {
        if let Some(value) = value {
            args.push(flag.into());
            args.push(value.clone());
        }
    }
    if let Some(max_steps) = env.max_steps {
        args.push("--max-steps".into());
        args.push(max_steps.to_string());
    }
    if let Some(mode) = &env.distribution_mode {
        args.push("--distribution-mode".into());
        args.push(mode.clone());
    }
    args.push("--seed".into());
    args.push(config.actors.seed.to_string());
}

/// Rollout actor `index` of `actors.count`; `shm`: it sends over the server's shm uplink.
pub fn actor_args(config: &RunConfig, grpc: &str, index: usize, shm: Option<&str>) -> Vec<String> {
    let actors = &config.actors;
    let levels = config.env.train_levels;
    let steps = config.learner.steps_per_update / (actors.count * actors.envs);
    let mut args: Vec<String> = vec!["actor".into(), "--server".into(), grpc.into()];
    env_args(config, &mut args);
    args.extend([
        "--envs".into(),
        actors.envs.to_string(),
        "--actor-id".into(),
        index.to_string(),
        "--first-slot".into(),
        (index * actors.envs).to_string(),
        "--steps".into(),
        steps.to_string(),
        "--mode".into(),
        match actors.mode {
            Mode::Sync => "sync".into(),
            Mode::Async => "async".into(),
        },
        "--train-levels".into(),
        format!("{}..{}", levels.start, levels.start + levels.count),
    ]);
    if let Some(name) = shm {
        args.extend(["--shm".into(), name.into()]);
    }
    args
}

/// The evaluator (actor id `actors.count`, one env), when `actors.eval_episodes > 0`.
pub fn evaluator_args(config: &RunConfig, grpc: &str) -> Option<Vec<String>> {
    let test = config.env.test_levels?;
    if config.actors.eval_episodes == 0 {
        return None;
    }
    let train = config.env.train_levels;
    let mut args: Vec<String> = vec!["actor".into(), "--server".into(), grpc.into()];
    env_args(config, &mut args);
    let id = config.actors.count;
    args.extend([
        "--evaluator".into(),
        "--actor-id".into(),
        id.to_string(),
        "--first-slot".into(),
        (id * config.actors.envs).to_string(),
        "--train-levels".into(),
        format!("{}..{}", train.start, train.start + train.count),
        "--test-levels".into(),
        format!("{}..{}", test.start, test.start + test.count),
        "--eval-episodes".into(),
        config.actors.eval_episodes.to_string(),
    ]);
    Some(args)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actors_split_the_slots_and_the_server_config_parses() {
        let config = super::super::resolve::resolve(&[], Default::default())
            .unwrap()
            .config;
        let a1 = actor_args(&config, "grpc://x:1", 1, Some("hs-1"));
        assert!(a1.ends_with(&["--shm".to_string(), "hs-1".to_string()]));
        assert!(!actor_args(&config, "grpc://x:1", 1, None).contains(&"--shm".to_string()));
        let slot = a1.iter().position(|a| a == "--first-slot").unwrap();
        assert_eq!(a1[slot + 1], "8");
        let steps = a1.iter().position(|a| a == "--steps").unwrap();
        assert_eq!(a1[steps + 1], "128");
        let text = server_toml(&config);
        let parsed: headstart_buffer_server::config::ServerConfig =
            toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        parsed.check().unwrap();
    }

    /// Every paper config in configs/ is runnable as a service (bar its dataset, which is
    /// not bundled) and every role's command line it plans is one that role accepts.
    #[test]
    fn every_paper_config_plans_command_lines_its_roles_accept() {
        use clap::Parser;
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs");
        let mut checked = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|e| e != "toml") {
                continue;
            }
            let config = RunConfig::load(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
            if let Err(error) = super::super::resolve::check_runnable(&config) {
                let message = format!("{error:#}");
                assert!(message.contains("no such file"), "{path:?}: {message}");
            }
            let grpc = "grpc://127.0.0.1:1";
            let mut lines = vec![
                learner_args(&config, grpc),
                actor_args(&config, grpc, 0, Some("hs-1")),
            ];
            lines.extend(evaluator_args(&config, grpc));
            if let Some(demos) = &config.demos
                && let Some(dataset) = &demos.dataset
            {
                lines.push(submit_args(dataset, demos.trajectories, grpc));
            }
            for line in lines {
                let argv = std::iter::once("headstart".to_owned()).chain(line.clone());
                if let Err(error) = crate::Cli::try_parse_from(argv) {
                    panic!("{path:?}: {line:?}: {error}");
                }
            }
            checked += 1;
        }
        assert!(checked >= 64, "only {checked} configs checked");
    }
}
