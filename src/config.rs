//! Run configuration: one TOML file per experiment (`configs/*.toml`), reproducing the
//! paper's settings (docs/METHOD.md 1-3). Every section is checked strictly
//! (`deny_unknown_fields`), so a misspelt key is an error, not a silent default.
//!
//! ```toml
//! name = "o1dlhb-pretrain3k-90"
//! reproduces = "Pre-training 3k BC steps, O1Dlhb, 90% buffer"
//! [env]       # task, level RNG, action order, training / test levels
//! [demos]     # dataset, low-data subset, buffer ranking and population
//! [learner]   # pre-training, concurrent BC, PPO preset and overrides
//! [actors]    # how many, envs each, sync/async, seed, evaluator
//! ```

use std::path::{Path, PathBuf};

use headstart_buffer_server::config::{Fill, Rank, TieBreak};
use headstart_envs::minigrid::{ActionOrder, RngKind, SeedRange, Task};
use headstart_envs::procgen::{DistributionMode, Game};
use headstart_learner::Backend;
use headstart_proto::SyncMode;
use serde::{Deserialize, Serialize};

/// A whole experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Run name (`runs/<name>/`).
    pub name: String,
    /// The paper experiment this file reproduces.
    pub reproduces: String,
    pub env: EnvSection,
    /// Offline demonstrations; absent for PPO only.
    #[serde(default)]
    pub demos: Option<DemosSection>,
    pub learner: LearnerSection,
    #[serde(default)]
    pub actors: ActorsSection,
}

/// Seeds `start .. start + count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Levels {
    pub start: u64,
    pub count: u64,
}

impl Levels {
    pub fn range(self) -> Result<SeedRange, String> {
        SeedRange::new(self.start, self.count).map_err(|e| e.to_string())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSection {
    /// MiniGrid id or alias (`O1Dlhb`, `MN12S10`), or `procgen:<game>`.
    pub task: String,
    /// MiniGrid level RNG: `numpy` (minigrid 3.x, the default) or `gym021` (the paper's levels).
    #[serde(default)]
    pub rng: Option<String>,
    /// MiniGrid action numbering: `upstream` (the default) or `paper`.
    #[serde(default)]
    pub action_order: Option<String>,
    /// Episode step limit when not the task's own (the paper's MN12S10 t_max = 480 run).
    #[serde(default)]
    pub max_steps: Option<u32>,
    /// Procgen `distribution_mode` (`easy` in the paper).
    #[serde(default)]
    pub distribution_mode: Option<String>,
    /// Training levels (MiniGrid 0..10,000; Procgen 0..200).
    pub train_levels: Levels,
    /// Held-out test levels (disjoint from the training levels).
    #[serde(default)]
    pub test_levels: Option<Levels>,
}

/// The demos table and what fills it. With a dataset its episodes are submitted before
/// training; without one (the paper's RAPID, stage 1) only the agent's own ranked episodes
/// fill the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemosSection {
    /// Dataset file (`docs/datasets.md`), relative to the working directory.
    #[serde(default)]
    pub dataset: Option<PathBuf>,
    /// Low-data runs: one trajectory on each of the dataset's first N levels (Appendix B).
    #[serde(default)]
    pub trajectories: Option<usize>,
    /// Low-data runs on chosen levels: one trajectory on each of these level seeds, instead
    /// of the dataset's first N levels (`trajectories`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levels: Option<Vec<u64>>,
    /// Capacity in (s,a) rows.
    #[serde(default = "default_capacity")]
    pub capacity: usize,
    /// The table's ranking (the buffer server's `demos.rank`).
    #[serde(default)]
    pub rank: Rank,
    /// How a small demo set populates the table (paper, Appendix B).
    #[serde(default)]
    pub fill: Fill,
    /// RAPID weights of S_ext, S_local, S_global (paper MiniGrid 1, 0.1, 0.001; Procgen 1, 0, 0).
    #[serde(default = "default_w0")]
    pub w0: f64,
    #[serde(default = "default_w1")]
    pub w1: f64,
    #[serde(default = "default_w2")]
    pub w2: f64,
    /// The paper's row-level truncation: the episode at the capacity cut-off may survive
    /// in part (off: only whole episodes are kept).
    #[serde(default)]
    pub row_truncation: bool,
    /// How near-equal scores are ordered: `newer` (exact ties only) or `longevity` (the
    /// paper's code: `S - 1e-10 * longevity`).
    #[serde(default)]
    pub tie_break: TieBreak,
    /// Observation bytes (MiB) the buffer server's table holds as received; beyond it,
    /// LZ4-compressed row by row (Procgen's Buffer_1ep table has no row cap). Left out of
    /// a resolved config at its default, so the plans (and hashes) of runs made before the
    /// key existed stay the same: it changes how rows are held, not what any run computes.
    #[serde(
        default = "default_obs_memory_budget_mb",
        skip_serializing_if = "is_default_obs_memory_budget_mb"
    )]
    pub obs_memory_budget_mb: u64,
}

impl DemosSection {
    /// The table RAPID runs on when a config has no `[demos]`: the paper's defaults, no
    /// dataset.
    pub fn rapid_defaults() -> Self {
        Self {
            dataset: None,
            trajectories: None,
            levels: None,
            capacity: default_capacity(),
            rank: Rank::default(),
            fill: Fill::default(),
            w0: default_w0(),
            w1: default_w1(),
            w2: default_w2(),
            row_truncation: false,
            tie_break: TieBreak::default(),
            obs_memory_budget_mb: default_obs_memory_budget_mb(),
        }
    }
}

fn default_capacity() -> usize {
    10_000
}
fn default_w0() -> f64 {
    1.0
}
fn default_w1() -> f64 {
    0.1
}
fn default_w2() -> f64 {
    0.001
}

fn default_obs_memory_budget_mb() -> u64 {
    headstart_buffer_server::config::DEFAULT_OBS_MEMORY_BUDGET_MB
}

fn is_default_obs_memory_budget_mb(mb: &u64) -> bool {
    *mb == default_obs_memory_budget_mb()
}

/// PPO values of the paper's Table A.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PpoPreset {
    Minigrid,
    Procgen,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerSection {
    /// BC steps on the demos before online RL (paper 0, 3,000 or 10,000).
    #[serde(default)]
    pub pretrain_steps: usize,
    /// BC after every PPO update with online episodes ranked into the demos table (the
    /// paper's concurrent IL); false = the demos only serve pre-training.
    #[serde(default)]
    pub concurrent: bool,
    /// BC steps after each update when concurrent (paper 5).
    #[serde(default = "default_bc_batches")]
    pub bc_batches: usize,
    /// Rows per BC step (paper 256).
    #[serde(default = "default_bc_batch_size")]
    pub bc_batch_size: usize,
    /// Frames per PPO update over all envs (MiniGrid 2,048; Procgen 16,384).
    pub steps_per_update: usize,
    /// Frames to train for (MiniGrid 10M; Procgen 25M).
    pub total_frames: u64,
    pub ppo: PpoPreset,
    /// Overrides of the preset.
    #[serde(default)]
    pub lr: Option<f64>,
    #[serde(default)]
    pub epochs: Option<usize>,
    #[serde(default)]
    pub minibatches: Option<usize>,
    #[serde(default)]
    pub gamma: Option<f64>,
    /// Seeds parameter init, minibatch shuffles and BC sampling.
    #[serde(default)]
    pub seed: u64,
    /// Episodes of the BC-only evaluation after pre-training, on env.train_levels and on
    /// env.test_levels when set (the paper's "BC only" lines; the `pretrain_eval` row of
    /// metrics.jsonl); 0: none. Only used when pretrain_steps > 0.
    #[serde(default = "default_pretrain_eval_episodes")]
    pub pretrain_eval_episodes: usize,
    /// BeBold intrinsic reward weight (the paper's O2Dlh collection run: 0.005).
    #[serde(default)]
    pub bebold: Option<f64>,
    /// Which code runs the PPO and BC steps: `auto` (the default: fused for the MiniGrid
    /// MLPs on the CPU, candle elsewhere), `candle` or `fused`.
    #[serde(default, skip_serializing_if = "Backend::is_auto")]
    pub backend: Backend,
}

fn default_pretrain_eval_episodes() -> usize {
    100
}

fn default_bc_batches() -> usize {
    5
}
fn default_bc_batch_size() -> usize {
    256
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorsSection {
    /// Actor processes.
    #[serde(default = "one")]
    pub count: usize,
    /// Envs per actor (the paper: 1 env in total).
    #[serde(default = "one")]
    pub envs: usize,
    #[serde(default)]
    pub mode: SyncMode,
    /// Run seed of levels and action sampling.
    #[serde(default)]
    pub seed: u64,
    /// Evaluation episodes per new version on `env.test_levels` (0: no evaluator).
    #[serde(default)]
    pub eval_episodes: usize,
}

fn one() -> usize {
    1
}

impl Default for ActorsSection {
    fn default() -> Self {
        Self {
            count: 1,
            envs: 1,
            mode: SyncMode::Sync,
            seed: 0,
            eval_episodes: 0,
        }
    }
}

/// A file that cannot be read, parsed or run.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

impl RunConfig {
    /// The demos table the run uses: `[demos]`, or the paper's defaults for a concurrent
    /// run without one (RAPID); None when no BC reads a table.
    pub fn table(&self) -> Option<DemosSection> {
        match &self.demos {
            Some(demos) => Some(demos.clone()),
            None if self.learner.concurrent => Some(DemosSection::rapid_defaults()),
            None => None,
        }
    }

    /// The offline dataset submitted before training, if any.
    pub fn dataset(&self) -> Option<&Path> {
        self.demos.as_ref()?.dataset.as_deref()
    }

    /// Reads, parses and checks a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::parse(&text).map_err(|message| ConfigError::Invalid {
            path: shown,
            message,
        })
    }

    /// Parses and checks TOML text.
    pub fn parse(text: &str) -> Result<Self, String> {
        let config: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        config.check()?;
        Ok(config)
    }

    /// Consistency beyond the types.
    pub fn check(&self) -> Result<(), String> {
        let env = &self.env;
        if env.task.starts_with("procgen:") {
            Game::from_task_id(&env.task).map_err(|e| format!("env.task: {e}"))?;
            if let Some(mode) = &env.distribution_mode {
                mode.parse::<DistributionMode>()
                    .map_err(|e| format!("env.distribution_mode: {e}"))?;
            }
            if env.rng.is_some() || env.action_order.is_some() {
                return Err("env.rng / env.action_order: only MiniGrid tasks have them".into());
            }
        } else {
            Task::from_id(&env.task).map_err(|e| format!("env.task: {e}"))?;
            if let Some(rng) = &env.rng {
                rng.parse::<RngKind>()
                    .map_err(|e| format!("env.rng: {e}"))?;
            }
            if let Some(order) = &env.action_order {
                order
                    .parse::<ActionOrder>()
                    .map_err(|e| format!("env.action_order: {e}"))?;
            }
            if env.distribution_mode.is_some() {
                return Err("env.distribution_mode: only Procgen tasks have one".into());
            }
        }
        let train = env
            .train_levels
            .range()
            .map_err(|e| format!("env.train_levels: {e}"))?;
        if let Some(test) = env.test_levels {
            let test = test.range().map_err(|e| format!("env.test_levels: {e}"))?;
            if train.overlaps(&test) {
                return Err("env.test_levels overlap env.train_levels".into());
            }
        }
        if env.max_steps == Some(0) {
            return Err("env.max_steps: must be at least 1".into());
        }
        let learner = &self.learner;
        let dataset = self.demos.as_ref().and_then(|d| d.dataset.as_ref());
        if learner.pretrain_steps > 0 && dataset.is_none() {
            return Err("learner.pretrain_steps needs demos.dataset".into());
        }
        if let Some(demos) = &self.demos {
            if demos.dataset.is_none() && demos.trajectories.is_some() {
                return Err("demos.trajectories needs demos.dataset".into());
            }
            if demos.trajectories == Some(0) {
                return Err("demos.trajectories: must be at least 1".into());
            }
            if let Some(levels) = &demos.levels {
                if demos.dataset.is_none() {
                    return Err("demos.levels needs demos.dataset".into());
                }
                if demos.trajectories.is_some() {
                    return Err("demos.levels and demos.trajectories: set one, not both".into());
                }
                if levels.is_empty() {
                    return Err("demos.levels: name at least one level".into());
                }
                // `demos submit` refuses it too (`one_per_listed_level`); checked here as
                // well so a run fails before it starts any process.
                let mut seen = std::collections::HashSet::new();
                if let Some(twice) = levels.iter().find(|&&level| !seen.insert(level)) {
                    return Err(format!("demos.levels: level {twice} is listed twice"));
                }
            }
            if demos.capacity == 0 {
                return Err("demos.capacity: must be at least 1".into());
            }
            if [demos.w0, demos.w1, demos.w2]
                .iter()
                .any(|w| !w.is_finite())
            {
                return Err("demos.w0/w1/w2: must be finite".into());
            }
            if learner.pretrain_steps == 0 && !learner.concurrent {
                return Err(
                    "[demos] is unused: set learner.pretrain_steps or learner.concurrent".into(),
                );
            }
            if demos.row_truncation && demos.rank != Rank::Rapid {
                return Err("demos.row_truncation: only the rapid ranking truncates".into());
            }
        }
        if learner.bebold.is_some_and(|c| !(c.is_finite() && c >= 0.0)) {
            return Err("learner.bebold: a finite weight >= 0".into());
        }
        if learner.bc_batch_size == 0 || learner.steps_per_update == 0 || learner.total_frames == 0
        {
            return Err(
                "learner.bc_batch_size / steps_per_update / total_frames: must be at least 1"
                    .into(),
            );
        }
        let actors = &self.actors;
        let envs = actors.count * actors.envs;
        if envs == 0 {
            return Err("actors.count and actors.envs: must be at least 1".into());
        }
        if !learner.steps_per_update.is_multiple_of(envs) {
            return Err(format!(
                "learner.steps_per_update {} is not a multiple of actors.count x actors.envs = {envs}",
                learner.steps_per_update
            ));
        }
        if actors.eval_episodes > 0 && env.test_levels.is_none() {
            return Err("actors.eval_episodes needs env.test_levels".into());
        }
        // An update's rollout batch travels as one message (actor to server, server to
        // learner); a batch over the transports' limit could never be delivered.
        let obs_bytes = if env.task.starts_with("procgen:") {
            headstart_envs::procgen::OBS_BYTES
        } else {
            7 * 7 * 3 // MiniGrid: the agent's 7x7 view, 3 codes a cell
        };
        let batch_bytes = learner
            .steps_per_update
            .saturating_mul(obs_bytes + ROLLOUT_STEP_BYTES);
        if batch_bytes > headstart_proto::MAX_MESSAGE_BYTES {
            return Err(format!(
                "learner.steps_per_update {}: a batch of {} MB exceeds the {} MB a message \
                 may carry; use at most {} steps an update",
                learner.steps_per_update,
                batch_bytes >> 20,
                headstart_proto::MAX_MESSAGE_BYTES >> 20,
                headstart_proto::MAX_MESSAGE_BYTES / (obs_bytes + ROLLOUT_STEP_BYTES)
            ));
        }
        Ok(())
    }
}

/// Bytes a rollout step carries beside its observation, rounded up for the encoding:
/// action, log-prob, value, reward, done, truncated, truncation value, level seed.
const ROLLOUT_STEP_BYTES: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
        name = "t"
        reproduces = "test"
        [env]
        task = "O1Dlhb"
        train_levels = { start = 0, count = 10000 }
        [learner]
        steps_per_update = 2048
        total_frames = 10000000
        ppo = "minigrid"
    "#;

    #[test]
    fn every_file_in_configs_parses_and_checks() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        assert!(files.len() >= 10, "configs/ holds {} files", files.len());
        let mut names = std::collections::BTreeSet::new();
        for file in &files {
            let text = std::fs::read_to_string(file).unwrap();
            assert!(
                text.trim_start().starts_with('#'),
                "{} must open with a comment naming the paper experiment",
                file.display()
            );
            let config = RunConfig::load(file).unwrap_or_else(|e| panic!("{e}"));
            assert!(
                names.insert(config.name.clone()),
                "duplicate name {}",
                config.name
            );
        }
    }

    #[test]
    fn defaults_are_the_papers_and_mistakes_are_refused() {
        let config = RunConfig::parse(MINIMAL).unwrap();
        assert_eq!(config.actors, ActorsSection::default());
        assert!(config.demos.is_none());
        assert_eq!(config.learner.bc_batches, 5);
        assert_eq!(config.learner.bc_batch_size, 256);
        // A misspelt key is an error, in any section.
        let typo = MINIMAL.replace("total_frames", "total_frame");
        assert!(RunConfig::parse(&typo).unwrap_err().contains("total_frame"));
        let extra = format!("{MINIMAL}\n[actors]\nenvz = 2\n");
        assert!(RunConfig::parse(&extra).is_err());
        // Pre-training without demos, unknown tasks, overlapping test levels.
        let pretrain = MINIMAL.replace("[learner]", "[learner]\npretrain_steps = 3000");
        assert!(
            RunConfig::parse(&pretrain)
                .unwrap_err()
                .contains("demos.dataset")
        );
        // RAPID: concurrent BC on the agent's own episodes needs no dataset.
        let rapid = MINIMAL.replace("[learner]", "[learner]\nconcurrent = true");
        assert!(RunConfig::parse(&rapid).unwrap().table().is_some());
        let rapid = format!("{rapid}\n[demos]\nrow_truncation = true\ntie_break = \"longevity\"\n");
        let table = RunConfig::parse(&rapid).unwrap().table().unwrap();
        assert!(table.row_truncation && table.dataset.is_none());
        assert_eq!(table.tie_break, TieBreak::Longevity);
        let subset = rapid.replace("[demos]", "[demos]\ntrajectories = 2");
        assert!(
            RunConfig::parse(&subset)
                .unwrap_err()
                .contains("demos.dataset")
        );
        // Chosen levels: with a dataset, not beside `trajectories`, each level once.
        let chosen = rapid.replace(
            "[demos]",
            "[demos]\ndataset = \"data/paper/O1Dlhb_90.safetensors\"\nlevels = [1094, 4906]",
        );
        let levels = RunConfig::parse(&chosen).unwrap().demos.unwrap().levels;
        assert_eq!(levels, Some(vec![1094, 4906]));
        let both = chosen.replace("\nlevels =", "\ntrajectories = 2\nlevels =");
        assert!(RunConfig::parse(&both).unwrap_err().contains("not both"));
        let twice = chosen.replace("[1094, 4906]", "[1094, 1094]");
        assert!(RunConfig::parse(&twice).unwrap_err().contains("level 1094"));
        let task = MINIMAL.replace("O1Dlhb", "O9Zzz");
        assert!(RunConfig::parse(&task).unwrap_err().contains("env.task"));
        let overlap = MINIMAL.replace(
            "train_levels = { start = 0, count = 10000 }",
            "train_levels = { start = 0, count = 10000 }\ntest_levels = { start = 9000, count = 100 }",
        );
        assert!(RunConfig::parse(&overlap).unwrap_err().contains("overlap"));
        let split = format!("{MINIMAL}\n[actors]\ncount = 3\n");
        assert!(RunConfig::parse(&split).unwrap_err().contains("multiple"));
        // The paper's Procgen update (16,384 frames of 64x64x3, ~200 MB) fits in one
        // message; four times as many frames would never be delivered.
        let procgen = MINIMAL
            .replace("\"O1Dlhb\"", "\"procgen:ninja\"")
            .replace("count = 10000", "count = 200")
            .replace("2048", "16384")
            .replace("\"minigrid\"", "\"procgen\"");
        RunConfig::parse(&procgen).unwrap();
        let huge = procgen.replace("16384", "65536");
        let error = RunConfig::parse(&huge).unwrap_err();
        assert!(error.contains("learner.steps_per_update 65536"), "{error}");
        assert!(error.contains("at most 21732 steps"), "{error}");
    }

    mod mutate {
        #![allow(dead_code)]
        include!("../tests/support/mutate.rs");
    }

    /// Damaged copies of every shipped config (truncations, bit flips, random bytes) are
    /// errors with a message, never a panic; the same files seed the `config` fuzz target.
    #[test]
    fn damaged_run_configs_are_errors_not_panics() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|entry| entry.unwrap().path())
            .collect();
        files.sort();
        for (index, path) in files.iter().step_by(8).enumerate() {
            let valid = std::fs::read(path).unwrap();
            for bytes in mutate::mutants(&valid, 7 + index as u64, 500) {
                if let Ok(text) = std::str::from_utf8(&bytes)
                    && let Err(message) = RunConfig::parse(text)
                {
                    assert!(!message.is_empty(), "{}", path.display());
                }
            }
        }
    }
}
