//! The command lines of a run's roles, from its config: the buffer server's TOML, the
//! learner, the rollout actors (global first slots `i x envs`, so the split of levels and
//! action streams is the same on every run) and an optional evaluator.

use std::path::Path;

use headstart_buffer_server::config::{DemosConfig, ServerConfig};

use crate::config::RunConfig;

/// The buffer server's config of a run: its demos table (`[demos]`, or the paper's RAPID
/// defaults for a concurrent run without one; a table that keeps nothing when no BC reads
/// one), seeded by the run seed, and the rollout hand-over mode of the actors.
pub fn server_config(config: &RunConfig) -> ServerConfig {
    let mut server = ServerConfig::default();
    if let Some(demos) = config.table() {
        server.demos = DemosConfig {
            capacity: demos.capacity,
            rank: demos.rank,
            fill: demos.fill,
            w0: demos.w0,
            w1: demos.w1,
            w2: demos.w2,
            row_truncation: demos.row_truncation,
            tie_break: demos.tie_break,
            seed: config.actors.seed,
            obs_memory_budget_mb: demos.obs_memory_budget_mb,
            ..DemosConfig::default()
        };
    } else {
        // No BC reads the table (PPO only): keep no episodes and count no observations. The
        // server's RAPID defaults would hold 10,000 rows nobody samples and count every
        // distinct observation, and on Procgen nearly every 12 KB frame is new: 1.4 GB of
        // server memory after one 16,384-frame update, growing with every update.
        server.demos.capacity = 1;
        server.demos.w1 = 0.0;
        server.demos.w2 = 0.0;
    }
    server.rollouts.mode = config.actors.mode;
    server
}

/// The buffer server's `--config` file: [`server_config`] as TOML.
pub fn server_toml(config: &RunConfig) -> String {
    toml::to_string(&server_config(config)).expect("a server config always serializes")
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

/// The `demos submit` line of a config's dataset: the whole file, or its low-data subset
/// (`demos.trajectories` or `demos.levels`); `None` when the config has no dataset.
pub fn submit_args(config: &RunConfig, grpc: &str) -> Option<Vec<String>> {
    let demos = config.demos.as_ref()?;
    let dataset = demos.dataset.as_ref()?;
    let mut args: Vec<String> = vec![
        "demos".into(),
        "submit".into(),
        dataset.display().to_string(),
        "--server".into(),
        grpc.into(),
    ];
    if let Some(trajectories) = demos.trajectories {
        args.push("--trajectories".into());
        args.push(trajectories.to_string());
    }
    if let Some(levels) = &demos.levels {
        let seeds: Vec<String> = levels.iter().map(u64::to_string).collect();
        args.push("--levels".into());
        args.push(seeds.join(","));
    }
    Some(args)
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
        (
            "--backend",
            (!learner.backend.is_auto()).then(|| learner.backend.to_string()),
        ),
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
        actors.mode.to_string(),
        "--train-levels".into(),
        format!("{}..{}", levels.start, levels.start + levels.count),
    ]);
    if let Some(name) = shm {
        args.extend(["--shm".into(), name.into()]);
    }
    args
}

/// The evaluator as actor `id` (a run's: `actors.count`; one env), when
/// `actors.eval_episodes > 0`.
pub fn evaluator_args(config: &RunConfig, grpc: &str, id: usize) -> Option<Vec<String>> {
    let test = config.env.test_levels?;
    if config.actors.eval_episodes == 0 {
        return None;
    }
    let train = config.env.train_levels;
    let mut args: Vec<String> = vec!["actor".into(), "--server".into(), grpc.into()];
    env_args(config, &mut args);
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
mod tests;
