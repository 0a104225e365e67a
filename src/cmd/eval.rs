//! `headstart eval RUN_DIR|FILE`: plays a trained policy on a level range and prints its
//! mean and spread of return, success rate, mean episode length and per-level results.
//!
//! What it reads: a run folder of `headstart train` (service mode:
//! `checkpoints/latest.safetensors`; `--serial`: `checkpoint.safetensors`), a checkpoint file
//! of either kind, or published weights (`headstart_policy::encode_weights`). A run folder's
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

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::Device;
use clap::Args;
use headstart_actor::{
    ActionChoice, ActorConfig, EpisodeResult, Evaluation, Policy, build_level_env, evaluate_levels,
    spread_levels,
};
use headstart_envs::minigrid::{ActionOrder, RngKind, SeedRange, Task};
use headstart_envs::procgen::{DistributionMode, Game};
use headstart_learner::Learner;
use headstart_learner::service::{HookFuture, PretrainEvaluator};
use headstart_policy::{ModelSpec, Network};
use serde_json::{Map, Value, json};

use super::bad_input;
use crate::config::RunConfig;

/// Episodes played at once (one batched forward pass per step over all of them); the
/// results do not depend on it.
const PARALLEL_EPISODES: usize = 16;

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

/// The settings an evaluated env's levels depend on beside its task, as flags: `headstart
/// eval` (unset: the run config's) and the learner's BC-only evaluation (the actors').
#[derive(Args, Debug, Clone, Default)]
pub struct EnvFlags {
    /// MiniGrid level RNG backend: numpy or gym021 (eval: the run config's, else numpy).
    #[arg(long)]
    pub rng: Option<String>,
    /// MiniGrid action order: upstream or paper (eval: the run config's, else upstream).
    #[arg(long)]
    pub action_order: Option<String>,
    /// MiniGrid episode time limit instead of the task's (eval: the run config's).
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// Procgen level distribution (eval: the run config's, else easy).
    #[arg(long)]
    pub distribution_mode: Option<String>,
}

/// The env an evaluation plays: task and the settings its levels depend on.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSettings {
    task: String,
    rng: RngKind,
    action_order: ActionOrder,
    max_steps: Option<u32>,
    distribution_mode: Option<DistributionMode>,
}

impl EnvSettings {
    /// Checks the task and that only its family's settings are given; errors are bad input
    /// naming the flag.
    pub fn parse(
        task: &str,
        rng: Option<&str>,
        action_order: Option<&str>,
        max_steps: Option<u32>,
        distribution_mode: Option<&str>,
    ) -> anyhow::Result<Self> {
        if task.starts_with("procgen:") {
            Game::from_task_id(task).map_err(|e| bad_input(format!("--task: {e}")))?;
            if rng.is_some() || action_order.is_some() || max_steps.is_some() {
                return Err(bad_input(format!(
                    "--rng / --action-order / --max-steps: only MiniGrid tasks have them, not {task}"
                )));
            }
        } else {
            Task::from_id(task).map_err(|e| bad_input(format!("--task: {e}")))?;
            if distribution_mode.is_some() {
                return Err(bad_input(format!(
                    "--distribution-mode: only Procgen tasks have one, not {task}"
                )));
            }
            if max_steps == Some(0) {
                return Err(bad_input("--max-steps: must be at least 1"));
            }
        }
        Ok(Self {
            task: task.to_owned(),
            rng: rng
                .map(str::parse)
                .transpose()
                .map_err(|e| bad_input(format!("--rng: {e}")))?
                .unwrap_or(RngKind::Numpy),
            action_order: action_order
                .map(str::parse)
                .transpose()
                .map_err(|e| bad_input(format!("--action-order: {e}")))?
                .unwrap_or(ActionOrder::Upstream),
            max_steps,
            distribution_mode: distribution_mode
                .map(str::parse)
                .transpose()
                .map_err(|e| bad_input(format!("--distribution-mode: {e}")))?,
        })
    }

    pub fn task(&self) -> &str {
        &self.task
    }

    /// An actor config carrying these settings (what `build_level_env` reads).
    fn actor_config(&self) -> ActorConfig {
        let mut config = ActorConfig::rollout("grpc://127.0.0.1:1", &self.task, 1, 0, 0);
        config.rng = self.rng;
        config.action_order = self.action_order;
        config.max_steps = self.max_steps;
        config.distribution_mode = self.distribution_mode;
        config
    }

    /// Checks that `policy` takes this env's observations and actions (bad input if not).
    fn check_fits(&self, policy: &Policy, source: &str) -> anyhow::Result<()> {
        let probe = build_level_env(&self.actor_config(), 0)?;
        policy
            .check_fits(probe.obs_shape().iter().product(), probe.num_actions())
            .map_err(|e| {
                bad_input(format!(
                    "{source}: the network does not fit --task {}: {e}",
                    self.task
                ))
            })
    }

    /// Plays one episode per entry of `levels` (see the module doc).
    fn play(
        &self,
        policy: &Policy,
        levels: &[u64],
        seed: u64,
        choice: ActionChoice,
    ) -> anyhow::Result<Vec<EpisodeResult>> {
        let config = self.actor_config();
        Ok(evaluate_levels(
            policy,
            levels,
            PARALLEL_EPISODES,
            seed,
            choice,
            |level| build_level_env(&config, level),
        )?)
    }
}

/// An evaluation's numbers: the summary, the spread of returns and per-level results.
struct Report {
    summary: Evaluation,
    std_return: f64,
    /// (level, episodes, mean return, success rate), by level.
    per_level: Vec<(u64, usize, f64, f64)>,
}

impl Report {
    fn of(policy_version: u64, episodes: &[EpisodeResult]) -> Self {
        let summary = Evaluation::of(policy_version, episodes);
        let mean = summary.mean_return;
        let variance = episodes
            .iter()
            .map(|e| (e.episode_return - mean).powi(2))
            .sum::<f64>()
            / episodes.len() as f64;
        let mut by_level: BTreeMap<u64, (usize, f64, usize)> = BTreeMap::new();
        for e in episodes {
            let entry = by_level.entry(e.level).or_default();
            entry.0 += 1;
            entry.1 += e.episode_return;
            entry.2 += usize::from(e.success);
        }
        let per_level = by_level
            .into_iter()
            .map(|(level, (n, total, wins))| (level, n, total / n as f64, wins as f64 / n as f64))
            .collect();
        Self {
            summary,
            std_return: variance.sqrt(),
            per_level,
        }
    }
}

/// Parses `A..B` into seeds A to B-1 (bad input naming `flag` unless A < B).
fn parse_range(flag: &str, text: &str) -> anyhow::Result<SeedRange> {
    super::parse_levels(flag, text)
}

/// The BC-only evaluation at the end of pre-training: the pre-trained policy on `episodes`
/// episodes of the training levels and, when set, of the test levels, sampled actions,
/// levels spread as `headstart eval` spreads them.
#[derive(Debug, Clone, PartialEq)]
pub struct PretrainEval {
    pub env: EnvSettings,
    /// None: no training-level part (a Procgen run on unlimited levels).
    pub train: Option<SeedRange>,
    pub test: Option<SeedRange>,
    pub episodes: usize,
    pub seed: u64,
}

impl PretrainEval {
    /// The settings of a run whose `--pretrain-eval-episodes` is `episodes`; None when 0.
    pub fn parse(
        env: EnvSettings,
        train: Option<&str>,
        test: Option<&str>,
        episodes: usize,
        seed: u64,
    ) -> anyhow::Result<Option<Self>> {
        let train = train
            .map(|t| parse_range("--train-levels", t))
            .transpose()?;
        let test = test.map(|t| parse_range("--test-levels", t)).transpose()?;
        if let (Some(train), Some(test)) = (train, test)
            && train.overlaps(&test)
        {
            return Err(bad_input(format!(
                "--test-levels {}..{} overlap the training levels {}..{}",
                test.start,
                test.end(),
                train.start,
                train.end()
            )));
        }
        Ok((episodes > 0).then_some(Self {
            env,
            train,
            test,
            episodes,
            seed,
        }))
    }

    /// The `pretrain_eval` metrics row of the policy `policy` after `pretrain_steps` BC
    /// steps. It carries `update`/`updates` 0 and `frames` 0 (so a resume's truncation
    /// keeps it) and no `return_mean100` or `wall_s` (so curves and fps skip it).
    pub fn row(&self, policy: &Policy, pretrain_steps: usize) -> anyhow::Result<Value> {
        let mut row = json!({
            "event": "pretrain_eval",
            "update": 0,
            "updates": 0,
            "frames": 0,
            "pretrain_steps": pretrain_steps,
            "policy_version": policy.version(),
            "pretrain_eval_episodes": self.episodes,
            "pretrain_eval_greedy": false,
        });
        for (range, prefix) in [
            (self.train, "pretrain_eval"),
            (self.test, "pretrain_eval_test"),
        ] {
            let Some(range) = range else { continue };
            let levels = spread_levels(range, self.episodes);
            let episodes = self
                .env
                .play(policy, &levels, self.seed, ActionChoice::Sampled)?;
            let report = Report::of(policy.version(), &episodes);
            row[format!("{prefix}_return")] = report.summary.mean_return.into();
            row[format!("{prefix}_return_std")] = report.std_return.into();
            row[format!("{prefix}_success")] = report.summary.success_rate.into();
            row[format!("{prefix}_length")] = report.summary.mean_length.into();
            row[format!("{prefix}_levels")] = json!([range.start, range.end()]);
        }
        Ok(row)
    }
}

/// The learner service's BC-only evaluation: the policy is built here, the episodes are
/// played on a blocking thread.
impl PretrainEvaluator for PretrainEval {
    fn evaluate<'a>(
        &'a self,
        learner: &'a Learner,
        version: u64,
        pretrain_steps: usize,
    ) -> HookFuture<'a, Map<String, Value>> {
        Box::pin(async move {
            let policy = learner_policy(learner, version)?;
            let eval = self.clone();
            let row =
                tokio::task::spawn_blocking(move || eval.row(&policy, pretrain_steps)).await??;
            match row {
                Value::Object(row) => Ok(row),
                other => Err(format!("the pretrain_eval row is not an object: {other}").into()),
            }
        })
    }
}

/// The policy of a learner's current parameters, as version `version` (no weights bytes;
/// the serial mode acts through the same inference network).
pub fn learner_policy(learner: &Learner, version: u64) -> anyhow::Result<Policy> {
    let network = Network::for_inference(
        &learner.config().spec,
        &learner.params().tensor_map(),
        learner.device(),
    )?;
    Ok(Policy::new(network, version))
}

/// What `SOURCE` resolved to: the file read, and the run config beside it, if any.
struct Source {
    file: PathBuf,
    config: Option<(PathBuf, RunConfig)>,
}

fn locate(source: &Path) -> anyhow::Result<Source> {
    let shown = source.display();
    if source.is_dir() {
        let service = source.join("checkpoints").join("latest.safetensors");
        let serial = source.join("checkpoint.safetensors");
        let file = if service.is_file() {
            service
        } else if serial.is_file() {
            serial
        } else {
            return Err(bad_input(format!(
                "{shown}: a run folder holds checkpoints/latest.safetensors (service) or \
                 checkpoint.safetensors (--serial); found neither"
            )));
        };
        return Ok(Source {
            file,
            config: read_config(&source.join("config.toml"))?,
        });
    }
    if !source.is_file() {
        return Err(bad_input(format!(
            "{shown}: no such run folder or checkpoint file"
        )));
    }
    // A checkpoint inside a run's `checkpoints/` folder: the run's config is one up.
    let beside = source
        .parent()
        .filter(|dir| dir.file_name().is_some_and(|n| n == "checkpoints"))
        .and_then(Path::parent)
        .map(|run| run.join("config.toml"));
    let config = match beside {
        Some(path) => read_config(&path)?,
        None => None,
    };
    Ok(Source {
        file: source.to_path_buf(),
        config,
    })
}

/// A run's `config.toml`, when there is one (one that does not load is bad input).
fn read_config(path: &Path) -> anyhow::Result<Option<(PathBuf, RunConfig)>> {
    if !path.is_file() {
        return Ok(None);
    }
    let config = RunConfig::load(path).map_err(|e| bad_input(e.to_string()))?;
    Ok(Some((path.to_path_buf(), config)))
}

/// The policy in `path`: a learner checkpoint (service or serial) or published weights.
fn load_policy(path: &Path) -> anyhow::Result<Policy> {
    let shown = path.display();
    let bytes = std::fs::read(path).map_err(|e| bad_input(format!("cannot read {shown}: {e}")))?;
    let not_checkpoint = match Learner::from_checkpoint_bytes_with(&bytes, &Device::Cpu) {
        Ok((learner, extra, _)) => {
            // The service learner stores the version it published; a serial run's is its
            // update count (what `train --serial` names its weights).
            let version = extra
                .get("version")
                .and_then(Value::as_u64)
                .unwrap_or(learner.counters().updates);
            return learner_policy(&learner, version);
        }
        Err(headstart_learner::LearnerError::Checkpoint { reason, .. }) => reason,
        Err(e) => e.to_string(),
    };
    match headstart_policy::decode_weights(&bytes, &Device::Cpu) {
        Ok(loaded) => {
            let network = Network::for_inference(&loaded.spec, &loaded.tensors, &Device::Cpu)?;
            Ok(Policy::new(network, loaded.policy_version))
        }
        Err(not_weights) => Err(bad_input(format!(
            "{shown} is neither a checkpoint ({not_checkpoint}) nor published weights ({not_weights})"
        ))),
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn published_weights_load_and_the_report_groups_by_level() {
        let spec = ModelSpec::minigrid();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let params = headstart_policy::Params::init(&spec, &mut rng, &Device::Cpu).unwrap();
        let bytes = headstart_policy::encode_weights(&spec, 7, &params.tensor_map()).unwrap();
        let dir = std::env::temp_dir().join(format!("eval-weights-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("weights.safetensors");
        std::fs::write(&path, &bytes).unwrap();
        let policy = load_policy(&path).unwrap();
        assert_eq!(policy.version(), 7);
        std::fs::write(&path, b"not safetensors").unwrap();
        let error = load_policy(&path).err().expect("not a policy file");
        assert!(crate::cmd::is_bad_input(&error), "{error:#}");
        let _ = std::fs::remove_dir_all(&dir);

        let episode = |level, episode_return, success| EpisodeResult {
            level,
            episode_return,
            success,
            length: 10,
        };
        let report = Report::of(
            7,
            &[
                episode(4, 1.0, true),
                episode(3, 0.0, false),
                episode(4, 0.5, true),
                episode(3, 0.5, false),
            ],
        );
        assert_eq!(report.summary.mean_return, 0.5);
        assert!((report.std_return - 0.125f64.sqrt()).abs() < 1e-12);
        assert_eq!(report.per_level, [(3, 2, 0.25, 0.0), (4, 2, 0.75, 1.0)]);
    }
}
