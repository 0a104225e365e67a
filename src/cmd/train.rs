//! `headstart train --serial`: a vector env and the learner in one process (no network), for
//! debugging and tests. Writes what the learner role writes, in the same layout:
//! `<run-dir>/metrics.jsonl` (one row per PPO update, the role's schema) and
//! `<run-dir>/checkpoints/latest.safetensors` (every `--checkpoint-every` updates and at the
//! end); `--resume` continues a run from its checkpoint, bit-identically.
//!
//! With `--demos`, BC samples the buffer server's own RAPID demos table (one in this
//! process), filled as `headstart demos submit` fills the server and fed every update's
//! finished episodes in the server's canonical order, so a sync service run with the same
//! seed and envs gives the same weights (README, "Determinism"). The checkpoint does not
//! carry the table: `--resume` refills it from the dataset and the replayed episodes.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use headstart_buffer_server::config::DemosConfig;
use headstart_buffer_server::demos::dataset::{demo_message, episode_header};
use headstart_buffer_server::demos::{DemoTable, Origin, TableError, canonical_order};
use headstart_envs::VecEnv;
use headstart_envs::minigrid::{
    ActionOrder, MiniGridVecEnv, RngKind, SeedRange, Task, VecEnvConfig,
};
use headstart_envs::procgen::{Game, ProcgenOptions, ProcgenVecEnv};
use headstart_learner::bc::{DemoBuffer, FinishedEpisode};
use headstart_learner::checkpoint::write_atomic;
use headstart_learner::metrics::UpdateRow;
use headstart_learner::serial::{SerialConfig, SerialRun};
use headstart_learner::service::LearnerEvent;
use headstart_learner::{Backend, BcBatch, BcConfig, LearnerConfig, LearnerError, PpoConfig};
use headstart_policy::ModelSpec;
use headstart_proto::dataset::DatasetReader;
use headstart_proto::v1::{Episode, EpisodeSource};

use super::bad_input;

/// How a service-mode run's actors send episodes and rollout chunks to the buffer server.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TransportArg {
    /// The server's shared-memory uplink (`buffer-server --shm`, a name unique to the run);
    /// heartbeats acknowledge it, weights and control stay on gRPC.
    Shm,
    /// SubmitEpisodes / SubmitRollouts calls.
    Grpc,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Without --serial: a run config (`configs/*.toml`; default: O1Dlhb from the bundled bot
    /// demos) and `section.key=value` overrides, run as buffer server + learner + actors.
    pub inputs: Vec<String>,
    /// Service mode: stop once the training return (mean of the last 100 finished
    /// episodes; only a full window counts) reaches this (default job: 0.8).
    #[arg(long)]
    pub target_return: Option<f64>,
    /// Service mode: stop once the evaluator's test return (a whole evaluation of
    /// `actors.eval_episodes` episodes on `env.test_levels`) reaches this.
    #[arg(long)]
    pub target_test_return: Option<f64>,
    /// Service mode: the buffer server's address (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:0")]
    pub listen: String,
    /// Service mode: the actors' uplink for episodes and rollout chunks (every role runs
    /// on this host, so shared memory by default).
    #[arg(long, value_enum, default_value = "shm")]
    pub transport: TransportArg,
    /// Run the env and the learner in this process (no network).
    #[arg(long)]
    pub serial: bool,
    /// MiniGrid task id (`MiniGrid-DoorKey-5x5-v0`, `DoorKey-5x5`, or an alias like `O1Dlhb`)
    /// or `procgen:<game>` (shared IMPALA network; CPU training of it is slow). --serial only.
    #[arg(long)]
    pub task: Option<String>,
    /// Demonstration dataset (safetensors, `headstart demos ...`) for BC.
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// BC steps before online RL (paper 3,000 or 10,000); needs --demos.
    #[arg(long, default_value_t = 0)]
    pub pretrain_steps: usize,
    /// BC steps after every PPO update (paper 5); used when --demos is given.
    #[arg(long, default_value_t = 5)]
    pub bc_batches: usize,
    /// Rows per BC step.
    #[arg(long, default_value_t = 256)]
    pub bc_batch_size: usize,
    /// Adam learning rate (PPO and BC); default Table A: MiniGrid 1e-4, Procgen 5e-4.
    #[arg(long)]
    pub lr: Option<f64>,
    /// --serial: which code runs the PPO and BC steps (auto, candle, fused; service mode:
    /// learner.backend).
    #[arg(long, default_value = "auto", value_name = "auto|candle|fused")]
    pub backend: Backend,
    /// Envs stepped in lock-step.
    #[arg(long, default_value_t = 16)]
    pub envs: usize,
    /// Frames per PPO update over all envs (a multiple of --envs).
    #[arg(long, default_value_t = 2048)]
    pub steps_per_update: usize,
    /// Seeds parameter init, action sampling, minibatch shuffles, BC sampling and levels.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Stop after this many frames (`--max-steps` is the episode limit everywhere else).
    #[arg(long, default_value_t = 10_000_000)]
    pub max_frames: u64,
    /// Output folder (default `runs/serial-<task>-s<seed>`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Training levels: seeds 0..N (paper: MiniGrid 10,000; Procgen 200, 0 = unlimited).
    #[arg(long, default_value_t = 10_000)]
    pub num_train_levels: u64,
    /// Level RNG backend: numpy (minigrid 3.x) or gym021 (the paper's levels).
    #[arg(long, default_value = "numpy")]
    pub rng: String,
    /// Action order: upstream (Farama) or paper.
    #[arg(long, default_value = "upstream")]
    pub action_order: String,
    /// Bootstrap from V(final obs) on time-outs (the paper treats them as terminal).
    #[arg(long)]
    pub bootstrap_on_timeout: bool,
    /// Write a checkpoint every N updates (0: only at the end).
    #[arg(long, default_value_t = 50)]
    pub checkpoint_every: u64,
    /// Continue the run in --run-dir from its checkpoint (same arguments as the original).
    #[arg(long)]
    pub resume: bool,
    /// --serial: episodes of the BC-only evaluation after pre-training (default 100; 0:
    /// none), on the training levels and --test-levels, written to metrics.jsonl as the
    /// `pretrain_eval` row (service mode: learner.pretrain_eval_episodes).
    #[arg(long)]
    pub pretrain_eval_episodes: Option<usize>,
    /// --serial: held-out test levels `A..B` the BC-only evaluation also plays (service
    /// mode: env.test_levels).
    #[arg(long)]
    pub test_levels: Option<String>,
}

/// Which environment family a `--task` names.
enum Family {
    Minigrid(Task),
    Procgen(Game),
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    if !args.serial {
        if args.pretrain_eval_episodes.is_some() || args.test_levels.is_some() {
            return Err(bad_input(
                "--pretrain-eval-episodes and --test-levels belong to --serial; without it, \
                 set learner.pretrain_eval_episodes and env.test_levels",
            ));
        }
        return super::train_service::run(args);
    }
    if !args.inputs.is_empty() {
        return Err(bad_input(
            "--serial takes flags only, not a config file or overrides",
        ));
    }
    let Some(task) = args.task.as_deref() else {
        return Err(bad_input("--serial needs --task"));
    };
    let family = if task.starts_with("procgen:") {
        Family::Procgen(Game::from_task_id(task).map_err(|e| bad_input(format!("--task: {e}")))?)
    } else {
        Family::Minigrid(Task::from_id(task).map_err(|e| bad_input(format!("--task: {e}")))?)
    };
    let rng_kind: RngKind = args
        .rng
        .parse()
        .map_err(|e| bad_input(format!("--rng: {e}")))?;
    let action_order: ActionOrder = args
        .action_order
        .parse()
        .map_err(|e| bad_input(format!("--action-order: {e}")))?;
    if args.envs == 0 {
        return Err(bad_input("--envs must be at least 1"));
    }
    if args.steps_per_update == 0 || !args.steps_per_update.is_multiple_of(args.envs) {
        return Err(bad_input(format!(
            "--steps-per-update {} must be a positive multiple of --envs {}",
            args.steps_per_update, args.envs
        )));
    }
    if args.pretrain_steps > 0 && args.demos.is_none() {
        return Err(bad_input("--pretrain-steps needs --demos"));
    }
    let pretrain_eval = serial_pretrain_eval(&args, task, matches!(family, Family::Procgen(_)))?;
    // Table A per family: MiniGrid separate MLPs, Procgen the shared IMPALA network.
    let (spec, ppo_defaults, name) = match &family {
        Family::Minigrid(task) => (
            ModelSpec::minigrid(),
            PpoConfig::minigrid(),
            task.short_name().to_string(),
        ),
        Family::Procgen(game) => (
            ModelSpec::procgen(),
            PpoConfig::procgen(),
            game.name().to_string(),
        ),
    };
    let ppo = PpoConfig {
        lr: args.lr.unwrap_or(ppo_defaults.lr),
        bootstrap_on_timeout: args.bootstrap_on_timeout,
        ..ppo_defaults
    };
    let bc = BcConfig {
        batch_size: args.bc_batch_size,
        pretrain_steps: args.pretrain_steps,
        bc_batches: args.bc_batches,
    };
    let config = SerialConfig {
        learner: LearnerConfig {
            spec,
            ppo,
            bc,
            seed: args.seed,
            backend: args.backend,
        },
        steps_per_update: args.steps_per_update,
        max_frames: args.max_frames,
    };
    config
        .learner
        .validate()
        .map_err(|e| bad_input(e.to_string()))?;
    let run_dir = args
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/serial-{name}-s{}", args.seed)));

    match family {
        Family::Minigrid(task) => {
            let demos = match &args.demos {
                Some(path) => Some(load_demos(
                    path,
                    task.info.gym_id,
                    Some(action_order),
                    args.seed,
                )?),
                None => None,
            };
            let levels = SeedRange::new(0, args.num_train_levels)
                .map_err(|e| bad_input(format!("--num-train-levels: {e}")))?;
            let env = MiniGridVecEnv::new(VecEnvConfig {
                task,
                rng_kind,
                action_order,
                num_envs: args.envs,
                levels,
                sampler_seed: args.seed,
                first_slot: 0,
            })?;
            drive(&args, config, env, demos, &run_dir, pretrain_eval)
        }
        Family::Procgen(game) => {
            let demos = match &args.demos {
                Some(path) => Some(load_demos(
                    path,
                    &format!("procgen-{}", game.name()),
                    None,
                    args.seed,
                )?),
                None => None,
            };
            // The paper's Procgen training levels: 200 levels from 0, easy mode.
            let num_levels = u32::try_from(args.num_train_levels)
                .map_err(|_| bad_input("--num-train-levels is too large for Procgen"))?;
            let options = ProcgenOptions {
                num_levels,
                rand_seed: args.seed as u32,
                ..ProcgenOptions::new(game, args.envs)
            };
            let env = ProcgenVecEnv::new(options)?;
            drive(&args, config, env, demos, &run_dir, pretrain_eval)
        }
    }
}

/// The BC-only evaluation of a serial run that pre-trains (None: no pre-training, or
/// `--pretrain-eval-episodes 0`): the run's env on its training levels (none for Procgen's
/// unlimited levels) and `--test-levels`, seeded by the run seed.
fn serial_pretrain_eval(
    args: &TrainArgs,
    task: &str,
    procgen: bool,
) -> anyhow::Result<Option<super::eval::PretrainEval>> {
    let episodes = args.pretrain_eval_episodes.unwrap_or(100);
    if args.pretrain_steps == 0 || episodes == 0 {
        return Ok(None);
    }
    let env = if procgen {
        super::eval::EnvSettings::parse(task, None, None, None, None)?
    } else {
        super::eval::EnvSettings::parse(
            task,
            Some(&args.rng),
            Some(&args.action_order),
            None,
            None,
        )?
    };
    let train = (args.num_train_levels > 0).then(|| format!("0..{}", args.num_train_levels));
    super::eval::PretrainEval::parse(
        env,
        train.as_deref(),
        args.test_levels.as_deref(),
        episodes,
        args.seed,
    )
}

/// The training loop for any vector env: pre-training, updates, metrics rows, checkpoints.
fn drive<E: VecEnv>(
    args: &TrainArgs,
    config: SerialConfig,
    env: E,
    mut demos: Option<SerialDemos>,
    run_dir: &Path,
    pretrain_eval: Option<super::eval::PretrainEval>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(run_dir)
        .with_context(|| format!("creating run dir {}", run_dir.display()))?;
    let checkpoint = run_dir.join("checkpoints").join("latest.safetensors");
    std::fs::create_dir_all(run_dir.join("checkpoints"))
        .with_context(|| format!("creating {}", run_dir.join("checkpoints").display()))?;
    let metrics_path = run_dir.join("metrics.jsonl");
    let device = headstart_policy::default_device()?;
    let mut run = if args.resume {
        let bytes = std::fs::read(&checkpoint).map_err(|e| {
            bad_input(format!(
                "--resume: cannot read {}: {e}",
                checkpoint.display()
            ))
        })?;
        let mut run = SerialRun::resume(&bytes, env, &device, demo_buffer(&mut demos))
            .map_err(|e| resume_error(&checkpoint, e))?;
        // The checkpoint must come from a run with these arguments (only --max-frames may change).
        let saved = SerialConfig {
            max_frames: config.max_frames,
            ..run.config().clone()
        };
        if saved != config {
            return Err(bad_input(format!(
                "--resume: {} was written with other arguments (saved {saved:?}, given {config:?})",
                checkpoint.display()
            )));
        }
        run.set_max_frames(config.max_frames);
        truncate_metrics(&metrics_path, run.learner().counters().updates)?;
        run
    } else {
        SerialRun::new(config.clone(), env, &device)?
    };
    let mut metrics = OpenOptions::new()
        .create(true)
        .append(args.resume)
        .write(true)
        .truncate(!args.resume)
        .open(&metrics_path)
        .with_context(|| format!("opening {}", metrics_path.display()))?;

    if let Some(loss) = run.pretrain(demo_buffer(&mut demos))? {
        tracing::info!(
            pretrain_steps = args.pretrain_steps,
            loss,
            "BC pre-training done"
        );
    }
    // The BC-only numbers, once, right after pre-training (a resumed run has its row).
    if let Some(eval) = pretrain_eval.filter(|_| !args.resume) {
        let policy = super::eval::learner_policy(run.learner(), run.learner().counters().updates)?;
        let row = eval.row(&policy, args.pretrain_steps)?;
        writeln!(metrics, "{row}")?;
        metrics.flush()?;
    }
    let mut last: Option<UpdateRow> = None;
    while !run.done() {
        let row = run.update(demo_buffer(&mut demos))?;
        // The learner role's line: the row tagged `"event": "update"`.
        let line = LearnerEvent::Update(Box::new(row.clone()));
        writeln!(metrics, "{}", headstart_learner::service::to_line(&line))?;
        metrics.flush()?;
        if args.checkpoint_every > 0 && row.update.is_multiple_of(args.checkpoint_every) {
            write_atomic(&checkpoint, &run.checkpoint_bytes()?)?;
        }
        tracing::info!(
            frames = row.frames,
            return_mean100 = row.return_mean100,
            fps = row.fps,
            "update"
        );
        last = Some(row);
    }
    write_atomic(&checkpoint, &run.checkpoint_bytes()?)?;
    let summary = serde_json::json!({
        "run_dir": run_dir.display().to_string(),
        "frames": run.learner().counters().frames,
        "updates": run.learner().counters().updates,
        "return_mean100": last.as_ref().and_then(|r| r.return_mean100),
        "success_rate100": last.as_ref().and_then(|r| r.success_rate100),
        "wall_s": last.as_ref().map(|r| r.wall_s),
    });
    println!("{summary}");
    Ok(())
}

/// A checkpoint that does not fit the given arguments is the user's input being wrong.
fn resume_error(path: &Path, e: LearnerError) -> anyhow::Error {
    match e {
        LearnerError::Checkpoint { reason, .. } => {
            bad_input(format!("--resume: checkpoint {}: {reason}", path.display()))
        }
        LearnerError::Config { .. } => {
            bad_input(format!("--resume: {e} (use the original run's arguments)"))
        }
        other => other.into(),
    }
}

/// Keeps only the metrics rows up to `updates` (rows written after the last checkpoint are
/// regenerated, identically, by the resumed run); the learner role resumes the same way.
fn truncate_metrics(path: &Path, updates: u64) -> anyhow::Result<()> {
    headstart_learner::checkpoint::truncate_metrics(path, "update", updates)
        .with_context(|| format!("dropping rows past update {updates}"))
}

/// The serial run's demos table: the buffer server's table type, with the server's default
/// settings (seeded by the run seed, as `headstart train` seeds its server's table).
struct SerialDemos {
    table: DemoTable,
    obs_len: usize,
    /// What every online episode's message carries (env id, level RNG, action order, obs).
    online: Episode,
}

impl DemoBuffer for SerialDemos {
    fn num_rows(&self) -> usize {
        self.table.rows()
    }

    fn obs_len(&self) -> usize {
        self.obs_len
    }

    fn sample_seeded(&mut self, batch_size: usize, seed: u64) -> Result<BcBatch, LearnerError> {
        let (obs, actions) = self.table.sample(batch_size, seed).map_err(|e| match e {
            TableError::Empty => LearnerError::Demos("the demos table is empty".into()),
            other => LearnerError::Demos(other.to_string()),
        })?;
        Ok(BcBatch { obs, actions })
    }

    /// What the server does when the learner takes version `version`'s batch: the
    /// version's episodes as actors submit them, in canonical order, as one insertion.
    fn add_online(
        &mut self,
        version: u64,
        episodes: Vec<FinishedEpisode>,
    ) -> Result<(), LearnerError> {
        let mut messages: Vec<Episode> = episodes
            .into_iter()
            .map(|e| Episode {
                level_seed: e.level_seed,
                observations: e.observations.into(),
                actions: e.actions.into(),
                rewards: e.rewards,
                terminated: e.terminated,
                truncated: e.truncated,
                policy_version: version,
                ..self.online.clone()
            })
            .collect();
        canonical_order(&mut messages);
        self.table.insert(messages, Origin::Online);
        Ok(())
    }
}

/// Loads a demo dataset into a demos table as one `SubmitDemos` call fills the server's,
/// checking it was recorded on `env_id` (and, for MiniGrid, with this action order).
fn load_demos(
    path: &Path,
    env_id: &str,
    action_order: Option<ActionOrder>,
    seed: u64,
) -> anyhow::Result<SerialDemos> {
    let mut reader = DatasetReader::open(path).map_err(|e| bad_input(format!("--demos: {e}")))?;
    let meta = reader.metadata().clone();
    if meta.env_id != env_id {
        return Err(bad_input(format!(
            "--demos {}: recorded on {}, training on {env_id}",
            path.display(),
            meta.env_id
        )));
    }
    if let Some(order) = action_order
        && meta.action_order != order.to_string()
    {
        return Err(bad_input(format!(
            "--demos {}: actions are in `{}` order, training uses `{order}` (pass --action-order {})",
            path.display(),
            meta.action_order,
            meta.action_order
        )));
    }
    if reader.num_steps() == 0 {
        return Err(bad_input(format!(
            "--demos {}: the dataset has no rows",
            path.display()
        )));
    }
    let header = episode_header(&meta);
    let mut demos = Vec::new();
    for episode in reader.episodes() {
        let episode = episode.map_err(|e| bad_input(format!("--demos {}: {e}", path.display())))?;
        if episode.is_empty() {
            return Err(bad_input(format!(
                "--demos {}: episode {} has no steps",
                path.display(),
                episode.index
            )));
        }
        demos.push(demo_message(&header, episode));
    }
    let mut table = DemoTable::new(DemosConfig {
        seed,
        ..DemosConfig::default()
    });
    table
        .check(&demos, Origin::Offline)
        .map_err(|e| bad_input(format!("--demos {}: {e}", path.display())))?;
    table.insert(demos, Origin::Offline);
    tracing::info!(rows = table.rows(), "loaded demonstrations");
    let online = Episode {
        source: EpisodeSource::Online as i32,
        ..header
    };
    Ok(SerialDemos {
        table,
        obs_len: meta.obs_len(),
        online,
    })
}

fn demo_buffer(demos: &mut Option<SerialDemos>) -> Option<&mut dyn DemoBuffer> {
    demos.as_mut().map(|t| t as &mut dyn DemoBuffer)
}
