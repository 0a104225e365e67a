//! The serial run itself: its flags checked and turned into a [`SerialConfig`], the env
//! built, and the loop of pre-training, updates, metrics rows and checkpoints, written in
//! the learner role's run-folder layout.

use std::path::{Path, PathBuf};

use anyhow::Context;
use headstart_envs::VecEnv;
use headstart_envs::minigrid::{
    ActionOrder, MiniGridVecEnv, RngKind, SeedRange, Task, VecEnvConfig,
};
use headstart_envs::procgen::{Game, ProcgenOptions, ProcgenVecEnv};
use headstart_learner::checkpoint::write_atomic;
use headstart_learner::metrics::{MetricsLog, UpdateRow};
use headstart_learner::serial::{SerialConfig, SerialRun};
use headstart_learner::service::LearnerEvent;
use headstart_learner::{BcConfig, LearnerConfig, LearnerError, PpoConfig};
use headstart_policy::ModelSpec;

use super::TrainArgs;
use super::serial_demos::{SerialDemos, demo_buffer, load_demos};
use crate::cmd::bad_input;

/// Which environment family a `--task` names.
enum Family {
    Minigrid(Task),
    Procgen(Game),
}

pub(super) fn run(args: TrainArgs) -> anyhow::Result<()> {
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
) -> anyhow::Result<Option<crate::cmd::eval::PretrainEval>> {
    let episodes = args.pretrain_eval_episodes.unwrap_or(100);
    if args.pretrain_steps == 0 || episodes == 0 {
        return Ok(None);
    }
    let env = if procgen {
        crate::cmd::eval::EnvSettings::parse(task, None, None, None, None)?
    } else {
        crate::cmd::eval::EnvSettings::parse(
            task,
            Some(&args.rng),
            Some(&args.action_order),
            None,
            None,
        )?
    };
    let train = (args.num_train_levels > 0).then(|| format!("0..{}", args.num_train_levels));
    crate::cmd::eval::PretrainEval::parse(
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
    pretrain_eval: Option<crate::cmd::eval::PretrainEval>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(run_dir)
        .with_context(|| format!("creating run dir {}", run_dir.display()))?;
    let checkpoint = run_dir.join("checkpoints").join("latest.safetensors");
    std::fs::create_dir_all(run_dir.join("checkpoints"))
        .with_context(|| format!("creating {}", run_dir.join("checkpoints").display()))?;
    let device = headstart_policy::default_device()?;
    tracing::info!(device = %headstart_policy::device_name(&device), "training device");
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
        run
    } else {
        SerialRun::new(config.clone(), env, &device)?
    };
    // The learner role's run-folder metrics: rows past the checkpoint are dropped on a
    // resume (and regenerated, identically), TensorBoard events beside them.
    let resumed_updates = args.resume.then(|| run.learner().counters().updates);
    let mut metrics = MetricsLog::open(run_dir, resumed_updates)
        .with_context(|| format!("opening the metrics of {}", run_dir.display()))?;

    if let Some(loss) = run.pretrain(demo_buffer(&mut demos))? {
        tracing::info!(
            pretrain_steps = args.pretrain_steps,
            loss,
            "BC pre-training done"
        );
    }
    // The BC-only numbers, once, right after pre-training (a resumed run has its row).
    if let Some(eval) = pretrain_eval.filter(|_| !args.resume) {
        let policy =
            crate::cmd::eval::learner_policy(run.learner(), run.learner().counters().updates)?;
        let mut row = eval.row(&policy, args.pretrain_steps)?;
        let mut row = row.as_object_mut().map(std::mem::take).unwrap_or_default();
        row.remove("event");
        metrics.append(&LearnerEvent::PretrainEval(row))?;
    }
    let mut last: Option<UpdateRow> = None;
    while !run.done() {
        let row = run.update(demo_buffer(&mut demos))?;
        // The learner role's line: the row tagged `"event": "update"`.
        metrics.append(&LearnerEvent::Update(Box::new(row.clone())))?;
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
