//! `demos generate --task procgen:<game>`: a uniformly random policy plays `--frames` env
//! steps on the training levels `--levels A..B` (libenv draws each episode's level uniformly
//! from them), and the finished episodes either go through a demos table with the paper's
//! Buffer_1ep settings (`--keep one-per-level`: one episode per level, the highest return,
//! fewer steps on a tie, `w1 = w2 = 0`, no row cap; the paper's Buffer_1ep_random) or
//! straight to the file (`--keep all`).
//!
//! Same arguments, same bytes: libenv's level streams are seeded by `--seed` (its
//! `rand_seed`), every env slot draws its actions from its own generator seeded by `--seed`
//! and the slot's index (so a slot's episodes do not depend on how the slots are batched),
//! and the kept episodes are written in level order.
//!
//! Memory: a running episode holds its frames until it ends (at most `--envs` x the game's
//! time limit x 12 KiB: 64 x 1,000 x 12 KiB = 786 MiB for Ninja), the table only the kept
//! episode of each level (compressed beyond `--obs-memory-budget-mb`).

use std::collections::BTreeSet;
use std::ops::Range;
use std::time::Instant;

use bytes::Bytes;
use clap::ValueEnum;
use headstart_buffer_server::config::{DemosConfig, Rank};
use headstart_buffer_server::demos::dataset::episode_header;
use headstart_buffer_server::demos::{DemoTable, Origin};
use headstart_envs::procgen::{
    DistributionMode, Game, MAX_ENVS_PER_HANDLE, NUM_ACTIONS, OBS_BYTES, OBS_SHAPE, ProcgenOptions,
    ProcgenVecEnv,
};
use headstart_envs::{EpisodeRecord, VecEnv};
use headstart_proto::dataset::{DatasetMetadata, DatasetSource, DatasetWriter, EpisodeRef};
use headstart_proto::v1::Episode;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde_json::json;

use super::dataset_error;
use super::generate::{GenerateArgs, PolicyKind};
use super::levels::parse_levels;
use crate::cmd::{bad_input, progress};

/// Which finished episodes the file keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum KeepRule {
    /// Every finished episode, in the order they end.
    All,
    /// Per level, the episode with the highest return, fewer steps on equal return (the
    /// paper's `store_one_episode`, Buffer_1ep).
    OnePerLevel,
}

impl KeepRule {
    pub fn name(self) -> &'static str {
        match self {
            KeepRule::All => "all",
            KeepRule::OnePerLevel => "one-per-level",
        }
    }
}

/// The training levels of the Procgen protocol (Cobbe et al. 2020, easy: 200 levels from 0).
const DEFAULT_LEVELS: Range<u64> = 0..200;
/// The slots of the paper's Procgen PPO (64 envs).
pub const DEFAULT_ENVS: usize = 64;

/// A checked Procgen generation: everything the file's bytes depend on.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcgenRun {
    pub game: Game,
    pub mode: DistributionMode,
    pub levels: Range<u64>,
    pub envs: usize,
    /// `--frames` rounded up to whole vector steps (a multiple of `envs`).
    pub frames: u64,
    pub seed: u64,
    pub keep: KeepRule,
}

impl ProcgenRun {
    /// Checks the arguments of a Procgen `demos generate`; every refusal names its flag.
    pub fn from_args(args: &GenerateArgs, game: Game) -> anyhow::Result<ProcgenRun> {
        if args.policy != PolicyKind::Random {
            return Err(bad_input(format!(
                "--policy bot: the expert bot plays MiniGrid only; procgen:{} takes --policy random",
                game.name()
            )));
        }
        if args.epsilon != 0.0 {
            return Err(bad_input("--epsilon applies to --policy bot only"));
        }
        for (given, flag) in [
            (args.episodes.is_some(), "--episodes"),
            (args.rng.is_some(), "--rng"),
            (args.action_order.is_some(), "--action-order"),
        ] {
            if given {
                return Err(bad_input(format!(
                    "{flag} applies to MiniGrid tasks; a Procgen run is sized by --frames"
                )));
            }
        }
        let frames = match args.frames {
            None => return Err(bad_input("--frames is required for Procgen tasks")),
            Some(0) => return Err(bad_input("--frames must be at least 1")),
            Some(frames) => frames,
        };
        let envs = args.envs.unwrap_or(DEFAULT_ENVS);
        if envs == 0 || envs > MAX_ENVS_PER_HANDLE {
            return Err(bad_input(format!(
                "--envs {envs}: must be in 1..={MAX_ENVS_PER_HANDLE}"
            )));
        }
        let mode = match &args.distribution_mode {
            None => DistributionMode::Easy,
            Some(text) => text
                .parse()
                .map_err(|e| bad_input(format!("--distribution-mode: {e}")))?,
        };
        let levels = match &args.levels {
            Some(text) => parse_levels(text)?,
            None => DEFAULT_LEVELS,
        };
        let i32_max = i32::MAX as u64;
        if args.seed > i32_max {
            return Err(bad_input(format!(
                "--seed {}: libenv's level generator takes a seed in 0..={i32_max}",
                args.seed
            )));
        }
        if levels.end > i32_max {
            return Err(bad_input(format!(
                "--levels {}..{}: Procgen level seeds end at {i32_max}",
                levels.start, levels.end
            )));
        }
        let frames = frames
            .div_ceil(envs as u64)
            .checked_mul(envs as u64)
            .ok_or_else(|| bad_input(format!("--frames {frames}: too many to count")))?;
        let run = ProcgenRun {
            game,
            mode,
            levels,
            envs,
            frames,
            seed: args.seed,
            keep: args.keep.unwrap_or(KeepRule::OnePerLevel),
        };
        // Anything else libenv would refuse (an unsupported mode of this game).
        run.options()
            .validate()
            .map_err(|e| bad_input(format!("procgen:{}: {e}", game.name())))?;
        Ok(run)
    }

    /// The libenv options: the benchmark's settings on `levels`, level streams from `seed`.
    pub fn options(&self) -> ProcgenOptions {
        let mut options = ProcgenOptions::new(self.game, self.envs);
        options.distribution_mode = self.mode;
        options.start_level = self.levels.start as u32;
        options.num_levels = (self.levels.end - self.levels.start) as u32;
        options.rand_seed = self.seed as u32;
        options
    }

    pub fn env_id(&self) -> String {
        format!("procgen:{}", self.game.name())
    }

    /// The file's metadata; `source_detail` is what made it, as JSON (`demos verify` reads
    /// the distribution mode and libenv seed back from it).
    pub fn metadata(&self) -> DatasetMetadata {
        let detail = json!({
            "generator": "headstart demos generate",
            "policy": "random",
            "actions": "uniform over the 15 actions, one pcg64 generator per env slot",
            "task": self.env_id(),
            "distribution_mode": self.mode.name(),
            "levels": format!("{}..{}", self.levels.start, self.levels.end),
            "frames": self.frames,
            "envs": self.envs,
            "seed": self.seed,
            "libenv_rand_seed": self.seed,
            "keep": self.keep.name(),
        });
        DatasetMetadata {
            env_id: self.env_id(),
            rng_backend: "procgen".to_owned(),
            action_order: "procgen".to_owned(),
            obs_shape: OBS_SHAPE.to_vec(),
            num_actions: NUM_ACTIONS as u32,
            source: DatasetSource::Random,
            source_detail: detail.to_string(),
        }
    }
}

/// The action generator of env slot `slot`: its own stream, so the actions a slot takes do
/// not depend on how many slots step beside it.
pub fn slot_rng(seed: u64, slot: usize) -> Pcg64 {
    Pcg64::seed_from_u64(seed ^ (slot as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// The episode a slot is playing: its level and, per step, the frame it acted on, the
/// action and the reward.
#[derive(Default)]
struct Running {
    level_seed: u64,
    obs: Vec<u8>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
}

/// A Procgen vector env under a uniformly random policy, yielding whole episodes.
pub struct RandomPlay {
    env: ProcgenVecEnv,
    rngs: Vec<Pcg64>,
    running: Vec<Running>,
    actions: Vec<u8>,
    header: Episode,
}

impl RandomPlay {
    /// `header` supplies the fields every episode shares (env id, RNG, action order, ...).
    pub fn new(options: ProcgenOptions, seed: u64, header: Episode) -> anyhow::Result<Self> {
        let env = ProcgenVecEnv::new(options)?;
        let envs = env.num_envs();
        let running = env
            .level_seeds()
            .iter()
            .map(|&level_seed| Running {
                level_seed,
                ..Running::default()
            })
            .collect();
        Ok(RandomPlay {
            rngs: (0..envs).map(|slot| slot_rng(seed, slot)).collect(),
            running,
            actions: vec![0; envs],
            env,
            header,
        })
    }

    /// Slots that are part-way through an episode (what stopping now would drop).
    pub fn unfinished(&self) -> usize {
        self.running
            .iter()
            .filter(|r| !r.actions.is_empty())
            .count()
    }

    /// Steps every slot once; the episodes that ended on this step, in slot order, each
    /// with the env's own record of it.
    pub fn step(&mut self) -> anyhow::Result<Vec<(Episode, EpisodeRecord)>> {
        for (action, rng) in self.actions.iter_mut().zip(&mut self.rngs) {
            *action = rng.random_range(0..NUM_ACTIONS as u8);
        }
        // The frame each action is taken in; the step overwrites it with the next one.
        let frames = self.env.observations();
        for (slot, running) in self.running.iter_mut().enumerate() {
            running
                .obs
                .extend_from_slice(&frames[slot * OBS_BYTES..(slot + 1) * OBS_BYTES]);
            running.actions.push(self.actions[slot]);
        }
        self.env.step(&self.actions)?;
        for (running, &reward) in self.running.iter_mut().zip(self.env.rewards()) {
            running.rewards.push(reward);
        }
        let mut finished = Vec::with_capacity(self.env.finished_episodes().len());
        for record in self.env.finished_episodes() {
            let slot = record.env_index;
            let next_level = self.env.level_seeds()[slot];
            let running = std::mem::replace(
                &mut self.running[slot],
                Running {
                    level_seed: next_level,
                    ..Running::default()
                },
            );
            // The level libenv says ended must be the one the slot started on.
            if running.level_seed != record.level_seed
                || running.actions.len() != record.length as usize
            {
                anyhow::bail!(
                    "env slot {slot}: libenv ended level {} after {} steps, the generator tracked level {} for {} steps",
                    record.level_seed,
                    record.length,
                    running.level_seed,
                    running.actions.len()
                );
            }
            finished.push((
                Episode {
                    level_seed: running.level_seed,
                    observations: Bytes::from(running.obs),
                    actions: Bytes::from(running.actions),
                    rewards: running.rewards,
                    terminated: self.env.terminated()[slot],
                    truncated: self.env.truncated()[slot],
                    ..self.header.clone()
                },
                *record,
            ));
        }
        Ok(finished)
    }
}

/// Writes one episode to the dataset.
fn write(writer: &mut DatasetWriter, episode: &Episode) -> anyhow::Result<()> {
    writer
        .write_episode(EpisodeRef::from(episode))
        .map_err(dataset_error)
}

pub fn run(args: &GenerateArgs, game: Game) -> anyhow::Result<()> {
    let run = ProcgenRun::from_args(args, game)?;
    let metadata = run.metadata();
    let started = Instant::now();
    // Created first, so a bad --out fails before the run rather than after it.
    let mut writer = DatasetWriter::create(&args.out, metadata.clone()).map_err(dataset_error)?;
    let mut play = RandomPlay::new(run.options(), run.seed, episode_header(&metadata))?;
    let mut table = (run.keep == KeepRule::OnePerLevel).then(|| {
        DemoTable::new(DemosConfig {
            rank: Rank::OnePerLevel,
            w1: 0.0,
            w2: 0.0,
            obs_memory_budget_mb: args.obs_memory_budget_mb,
            ..DemosConfig::default()
        })
    });
    let envs = run.envs as u64;
    let steps = run.frames / envs;
    // Levels an episode ended on, and those with a successful one.
    let (mut levels, mut solved) = (BTreeSet::new(), BTreeSet::new());
    let (mut episodes, mut successes, mut nonzero) = (0u64, 0u64, 0u64);
    let _bar = progress::start("generate", run.frames, "frames");
    // Off a terminal, about 50 progress lines over the run.
    let line_every = (steps / 50).max(1);
    for step in 1..=steps {
        let finished = play.step()?;
        if !finished.is_empty() {
            let mut batch = Vec::with_capacity(finished.len());
            for (episode, record) in finished {
                episodes += 1;
                successes += u64::from(record.success);
                nonzero += u64::from(record.episode_return > 0.0);
                levels.insert(record.level_seed);
                if record.success {
                    solved.insert(record.level_seed);
                }
                match &mut table {
                    Some(_) => batch.push(episode),
                    None => write(&mut writer, &episode)?,
                }
            }
            if let Some(table) = &mut table {
                table.insert(batch, Origin::Online);
            }
        }
        let frames = step * envs;
        progress::set(
            frames,
            format!(
                "{episodes} episodes, {} of {} levels solved",
                solved.len(),
                levels.len()
            ),
        );
        if !progress::shown() && (step % line_every == 0 || step == steps) {
            let wall = started.elapsed().as_secs_f64();
            let rate = frames as f64 / wall.max(1e-9);
            progress::say(format!(
                "[generate] {frames}/{} frames | {episodes} episodes | {} of {} levels solved | {rate:.0} frames/s | ETA {:.0} s",
                run.frames,
                solved.len(),
                levels.len(),
                (run.frames - frames) as f64 / rate.max(1e-9),
            ));
        }
    }
    let unfinished = play.unfinished();
    if let Some(table) = &table {
        table
            .check_invariants()
            .map_err(|e| anyhow::anyhow!("the demos table: {e}"))?;
        let mut held: Vec<_> = table.episodes().map(|(_, stored)| stored).collect();
        held.sort_by_key(|stored| stored.episode.level_seed);
        for stored in held {
            write(&mut writer, &DemoTable::export(stored))?;
        }
    }
    let rows = writer.num_steps() as u64;
    if writer.num_episodes() == 0 {
        anyhow::bail!(
            "no episode ended in {} frames ({} slots): nothing to write; give more --frames",
            run.frames,
            run.envs
        );
    }
    let written = writer.finish().map_err(dataset_error)?;
    let wall_s = started.elapsed().as_secs_f64();
    let ratio = |n: u64| {
        if episodes == 0 {
            0.0
        } else {
            n as f64 / episodes as f64
        }
    };
    let table_stats = table.as_ref().map(|t| t.stats());
    println!(
        "{}",
        json!({
            "out": args.out.display().to_string(),
            "task": run.env_id(),
            "distribution_mode": run.mode.name(),
            "policy": "random",
            "keep": run.keep.name(),
            "levels": format!("{}..{}", run.levels.start, run.levels.end),
            "seed": run.seed,
            "envs": run.envs,
            "frames": run.frames,
            "episodes": episodes,
            "unfinished_episodes_dropped": unfinished,
            "levels_seen": levels.len(),
            "levels_solved": solved.len(),
            "success_ratio": ratio(successes),
            "nonzero_return_ratio": ratio(nonzero),
            "episodes_kept": written.num_episodes,
            "levels_kept": table_stats.map(|s| s.levels),
            "levels_kept_nonzero_return": table.as_ref().map(|t| t.episodes().filter(|(_, s)| s.ext > 0.0).count()),
            "rows": rows,
            "file_bytes": written.file_bytes,
            "obs_memory_budget_mb": args.obs_memory_budget_mb,
            "table_obs_bytes_raw": table_stats.map(|s| s.obs_bytes_raw),
            "table_obs_bytes_lz4": table_stats.map(|s| s.obs_bytes_lz4),
            "wall_s": wall_s,
            "frames_per_s": run.frames as f64 / wall_s.max(1e-9),
        })
    );
    Ok(())
}
