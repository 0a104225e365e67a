//! `demos generate`: episodes from the expert bot (optionally epsilon-noisy) or a uniformly
//! random policy, written as a dataset. MiniGrid: episode i plays level `A + i mod (B - A)`,
//! so the levels are covered evenly and the file is a pure function of the arguments.
//! Procgen (`--task procgen:<game>`, random policy only): `generate_procgen`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use headstart_buffer_server::config::DEFAULT_OBS_MEMORY_BUDGET_MB;
use headstart_envs::bot::{self, BotError, DemoPolicy, RecordedEpisode};
use headstart_envs::minigrid::{MiniGridEnv, NUM_ACTIONS};
use headstart_envs::procgen::Game;
use headstart_proto::dataset::{DatasetMetadata, DatasetSource, DatasetWriter, EpisodeRef};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde_json::json;

use super::dataset_error;
use super::generate_procgen::{self, KeepRule};
use super::levels::{parse_action_order, parse_levels, parse_rng, parse_task};
use crate::cmd::bad_input;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyKind {
    /// The breadth-first expert planner (shortest plans).
    Bot,
    /// Uniformly random actions until the episode ends.
    Random,
}

#[derive(Args)]
pub struct GenerateArgs {
    /// Task id: gym id, short id (DoorKey-5x5) or the paper's alias (O1Dlhb, O2Dlh, MN7S8,
    /// MN12S10), or `procgen:<game>` (random policy only).
    #[arg(long)]
    pub task: String,
    /// MiniGrid: number of episodes to record.
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Procgen: env steps to play, summed over the slots (rounded up to whole vector steps).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Procgen: env slots stepped together (default 64).
    #[arg(long)]
    pub envs: Option<usize>,
    /// Procgen: easy (default) or hard.
    #[arg(long)]
    pub distribution_mode: Option<String>,
    /// Procgen: which finished episodes the file keeps (default one-per-level, the paper's
    /// Buffer_1ep; all: every one).
    #[arg(long, value_enum)]
    pub keep: Option<KeepRule>,
    /// Procgen, one-per-level: observation MiB the table holds uncompressed before it
    /// LZ4-compresses further episodes (memory only; the file is the same).
    #[arg(long, default_value_t = DEFAULT_OBS_MEMORY_BUDGET_MB)]
    pub obs_memory_budget_mb: u64,
    /// MiniGrid: RNG that turns level seeds into layouts: numpy (default, minigrid 3.x) or
    /// gym021 (the paper's levels).
    #[arg(long)]
    pub rng: Option<String>,
    /// MiniGrid: action numbering stored in the file: upstream (default) or paper.
    #[arg(long)]
    pub action_order: Option<String>,
    /// Level seeds A..B (half-open). MiniGrid: played in order and cycled, default
    /// 0..episodes. Procgen: libenv draws each episode's level uniformly from them, default
    /// 0..200 (the benchmark's training levels).
    #[arg(long)]
    pub levels: Option<String>,
    /// Who acts.
    #[arg(long, value_enum, default_value_t = PolicyKind::Bot)]
    pub policy: PolicyKind,
    /// Bot only: probability of a uniformly random action at each step (the bot replans after it).
    #[arg(long, default_value_t = 0.0)]
    pub epsilon: f64,
    /// Seeds the random actions (epsilon noise, random policy); Procgen: also libenv's level
    /// streams (at most 2^31 - 1).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Bot only: states one search may visit before the level is skipped.
    #[arg(long, default_value_t = bot::DEFAULT_MAX_STATES)]
    pub max_states: usize,
    /// Output dataset (.safetensors).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: &GenerateArgs) -> anyhow::Result<()> {
    if args.task.starts_with("procgen:") {
        let game = Game::from_task_id(&args.task).map_err(|e| bad_input(format!("--task: {e}")))?;
        return generate_procgen::run(args, game);
    }
    let task = parse_task(&args.task)?;
    let rng_kind = parse_rng(args.rng.as_deref().unwrap_or("numpy"))?;
    let order = parse_action_order(args.action_order.as_deref().unwrap_or("upstream"))?;
    for (given, flag) in [
        (args.frames.is_some(), "--frames"),
        (args.envs.is_some(), "--envs"),
        (args.distribution_mode.is_some(), "--distribution-mode"),
        (args.keep.is_some(), "--keep"),
    ] {
        if given {
            return Err(bad_input(format!(
                "{flag} applies to Procgen tasks; a MiniGrid run records --episodes"
            )));
        }
    }
    let episodes = match args.episodes {
        None => return Err(bad_input("--episodes is required for MiniGrid tasks")),
        Some(0) => return Err(bad_input("--episodes must be at least 1")),
        Some(episodes) => episodes,
    };
    let levels = match &args.levels {
        Some(text) => parse_levels(text)?,
        None => 0..episodes,
    };
    if !(0.0..=1.0).contains(&args.epsilon) {
        return Err(bad_input(format!(
            "--epsilon {} is not a probability in [0, 1]",
            args.epsilon
        )));
    }
    if args.policy == PolicyKind::Random && args.epsilon != 0.0 {
        return Err(bad_input("--epsilon applies to --policy bot only"));
    }
    let (source, detail) = match args.policy {
        PolicyKind::Bot => (
            DatasetSource::Bot,
            format!(
                "bfs bot, epsilon {}, seed {}, levels {}..{}",
                args.epsilon, args.seed, levels.start, levels.end
            ),
        ),
        PolicyKind::Random => (
            DatasetSource::Random,
            format!(
                "uniform random policy, seed {}, levels {}..{}",
                args.seed, levels.start, levels.end
            ),
        ),
    };
    let metadata = DatasetMetadata {
        env_id: task.info.gym_id.to_owned(),
        rng_backend: rng_kind.name().to_owned(),
        action_order: order.name().to_owned(),
        obs_shape: vec![7, 7, 3],
        num_actions: NUM_ACTIONS as u32,
        source,
        source_detail: detail,
    };
    let started = Instant::now();
    let mut writer = DatasetWriter::create(&args.out, metadata).map_err(dataset_error)?;
    let mut env = MiniGridEnv::new(task, rng_kind, order);
    let mut rng = Pcg64::seed_from_u64(args.seed);
    let level_count = levels.end - levels.start;
    let mut skipped: Vec<serde_json::Value> = Vec::new();
    let (mut successes, mut return_sum, mut random_actions) = (0u64, 0f64, 0u64);
    let mut attempt = 0u64;
    let _bar = crate::cmd::progress::start("generate", episodes, "episodes");
    while (writer.num_episodes() as u64) < episodes {
        if skipped.len() as u64 >= level_count {
            anyhow::bail!(
                "the bot found no plan on {} levels; giving up (first: {})",
                skipped.len(),
                skipped[0]
            );
        }
        let level_seed = levels.start + attempt % level_count;
        attempt += 1;
        let mut policy = match args.policy {
            PolicyKind::Bot => DemoPolicy::Expert {
                epsilon: args.epsilon,
                rng: &mut rng,
                max_states: args.max_states,
            },
            PolicyKind::Random => DemoPolicy::Random { rng: &mut rng },
        };
        let episode: RecordedEpisode = match bot::run_episode(&mut env, level_seed, &mut policy) {
            Ok(episode) => episode,
            Err(
                error @ (BotError::NoPlan { .. }
                | BotError::TooManyStates { .. }
                | BotError::Unsupported(_)),
            ) => {
                tracing::warn!(level_seed, %error, "bot skipped level");
                skipped.push(json!({ "level_seed": level_seed, "reason": error.to_string() }));
                continue;
            }
            Err(error) => return Err(error).with_context(|| format!("level {level_seed}")),
        };
        successes += u64::from(episode.success);
        random_actions += u64::from(episode.random_actions);
        return_sum += episode.rewards.iter().map(|&r| f64::from(r)).sum::<f64>();
        writer
            .write_episode(EpisodeRef {
                level_seed,
                obs: &episode.obs,
                actions: &episode.actions,
                rewards: &episode.rewards,
            })
            .map_err(dataset_error)?;
        crate::cmd::progress::set(
            writer.num_episodes() as u64,
            format!("{successes} solved, {} skipped", skipped.len()),
        );
    }
    let steps = writer.num_steps() as u64;
    let written = writer.finish().map_err(dataset_error)?;
    let episodes = written.num_episodes as f64;
    // Levels attempted: every distinct level tried (solved or skipped).
    let levels_tried = attempt.min(level_count);
    println!(
        "{}",
        json!({
            "out": args.out.display().to_string(),
            "task": task.short_name(),
            "rng": rng_kind.name(),
            "action_order": order.name(),
            "policy": match args.policy { PolicyKind::Bot => "bot", PolicyKind::Random => "random" },
            "epsilon": args.epsilon,
            "episodes": written.num_episodes,
            "steps": steps,
            "file_bytes": written.file_bytes,
            "levels_tried": levels_tried,
            "skipped_levels": skipped,
            "solved_fraction_of_attempts": written.num_episodes as f64 / (written.num_episodes as f64 + skipped.len() as f64),
            "success_rate": successes as f64 / episodes,
            "mean_length": steps as f64 / episodes,
            "mean_return": return_sum / episodes,
            "random_action_fraction": random_actions as f64 / steps as f64,
            "elapsed_s": started.elapsed().as_secs_f64(),
        })
    );
    Ok(())
}
