//! Serial mode: one vector env and the learner in one process, no network (debugging, tests).
//!
//! Loop: optional BC pre-training; then per update { collect `steps_per_update` frames with
//! the current policy; one PPO update; `bc_batches` BC steps; one metrics row }.
//!
//! Checkpoints hold the learner state plus the serial state (action RNG, episode window,
//! wall time) and the log of every action sent to the env. The [`VecEnv`] contract has no
//! snapshot, so resuming rebuilds the env from its config and replays the logged actions
//! (envs are deterministic given their config): the resumed run continues bit-identically.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use headstart_envs::{EpisodeRecord, VecEnv};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::bc::DemoSource;
use crate::error::LearnerError;
use crate::learner::{Learner, LearnerConfig, seeded_rng};
use crate::metrics::{EpisodeWindow, MetricsRow, finite};
use crate::rollout::collect_rollout;

/// Serial-mode settings beyond the learner's own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SerialConfig {
    pub learner: LearnerConfig,
    /// Frames per update over all envs (paper 2048); must be a multiple of the env count.
    pub steps_per_update: usize,
    /// Stop once this many frames have been collected.
    pub max_frames: u64,
}

#[derive(Serialize, Deserialize)]
struct SerialState {
    serial: SerialConfig,
    #[serde(with = "crate::learner::rng_json")]
    action_rng: Pcg64,
    window: EpisodeWindow,
    wall_s: f64,
    pretrained: bool,
}

/// A serial training run in progress.
pub struct SerialRun<E: VecEnv> {
    config: SerialConfig,
    learner: Learner,
    env: E,
    /// Samples rollout actions (its own stream, so BC/shuffles do not shift it).
    action_rng: Pcg64,
    window: EpisodeWindow,
    /// Every action sent to the env, in order (for exact resume by replay).
    action_log: Vec<u8>,
    pretrained: bool,
    wall_offset: f64,
    started: Instant,
}

impl<E: VecEnv> SerialRun<E> {
    /// A fresh run on `env` (reset here).
    pub fn new(config: SerialConfig, mut env: E, device: &Device) -> Result<Self, LearnerError> {
        check(&config, &env)?;
        env.reset()?;
        let action_rng = seeded_rng(config.learner.seed, 3);
        let learner = Learner::new(config.learner.clone(), device)?;
        Ok(Self {
            config,
            learner,
            env,
            action_rng,
            window: EpisodeWindow::new(100),
            action_log: Vec::new(),
            pretrained: false,
            wall_offset: 0.0,
            started: Instant::now(),
        })
    }

    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    pub fn config(&self) -> &SerialConfig {
        &self.config
    }

    /// Changes where the run stops (a resumed run may go further than first planned).
    pub fn set_max_frames(&mut self, max_frames: u64) {
        self.config.max_frames = max_frames;
    }

    pub fn window(&self) -> &EpisodeWindow {
        &self.window
    }

    /// Whether `max_frames` has been reached.
    pub fn done(&self) -> bool {
        self.learner.counters().frames >= self.config.max_frames
    }

    /// Runs the configured BC pre-training once (a no-op after the first call or with 0 steps).
    /// Returns the mean pre-training loss.
    pub fn pretrain(
        &mut self,
        demos: Option<&mut dyn DemoSource>,
    ) -> Result<Option<f64>, LearnerError> {
        let steps = self.config.learner.bc.pretrain_steps;
        if self.pretrained || steps == 0 {
            self.pretrained = true;
            return Ok(None);
        }
        let demos = demos.ok_or_else(|| {
            LearnerError::Demos(format!("pretrain_steps = {steps} needs demonstrations"))
        })?;
        let loss = self.learner.bc_steps(demos, steps)?;
        self.pretrained = true;
        Ok(finite(loss))
    }

    /// One update: rollout, PPO, concurrent BC; returns its metrics row.
    pub fn update(
        &mut self,
        demos: Option<&mut dyn DemoSource>,
    ) -> Result<MetricsRow, LearnerError> {
        let t0 = Instant::now();
        let num_steps = self.config.steps_per_update / self.env.num_envs();
        let mut episodes: Vec<EpisodeRecord> = Vec::new();
        let rollout = collect_rollout(
            &mut self.env,
            self.learner.network(),
            num_steps,
            self.config.learner.ppo.bootstrap_on_timeout,
            &mut self.action_rng,
            &mut episodes,
        )?;
        self.action_log.extend_from_slice(&rollout.actions);
        for ep in &episodes {
            self.window.push(ep);
        }
        let stats = self.learner.ppo_update(&rollout)?;
        // Concurrent imitation: bc_batches BC steps after each PPO update.
        let bc_batches = self.config.learner.bc.bc_batches;
        let bc_loss = match demos {
            Some(d) if bc_batches > 0 && d.num_rows() > 0 => {
                finite(self.learner.bc_steps(d, bc_batches)?)
            }
            _ => None,
        };
        let c = self.learner.counters();
        Ok(MetricsRow {
            frames: c.frames,
            updates: c.updates,
            return_mean100: self.window.mean_return(),
            success_rate100: self.window.success_rate(),
            fps: rollout.len() as f64 / t0.elapsed().as_secs_f64(),
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            clipfrac: stats.clipfrac,
            explained_variance: finite(stats.explained_variance),
            bc_loss,
            wall_s: self.wall_offset + self.started.elapsed().as_secs_f64(),
            episodes: self.window.total,
        })
    }

    /// The whole run state as checkpoint bytes.
    pub fn checkpoint_bytes(&self) -> Result<Vec<u8>, LearnerError> {
        let state = SerialState {
            serial: self.config.clone(),
            action_rng: self.action_rng.clone(),
            window: self.window.clone(),
            wall_s: self.wall_offset + self.started.elapsed().as_secs_f64(),
            pretrained: self.pretrained,
        };
        let extra = serde_json::to_value(&state).map_err(|e| LearnerError::Checkpoint {
            path: String::new(),
            reason: e.to_string(),
        })?;
        let log = Tensor::from_slice(&self.action_log, self.action_log.len(), &Device::Cpu)?;
        self.learner
            .checkpoint_bytes_with(&extra, vec![("serial/action_log".into(), log)])
    }

    /// Resumes from [`SerialRun::checkpoint_bytes`] on a freshly built `env` with the same
    /// config as the original: resets it and replays the logged actions.
    pub fn resume(bytes: &[u8], mut env: E, device: &Device) -> Result<Self, LearnerError> {
        let bad = |reason: String| LearnerError::Checkpoint {
            path: String::new(),
            reason,
        };
        let (learner, extra, mut blobs) = Learner::from_checkpoint_bytes_with(bytes, device)?;
        let state: SerialState =
            serde_json::from_value(extra).map_err(|e| bad(format!("serial state: {e}")))?;
        check(&state.serial, &env)?;
        let log = blobs
            .remove("serial/action_log")
            .ok_or_else(|| bad("no `serial/action_log`".into()))?;
        let log: Vec<u8> = log.to_dtype(DType::U8)?.to_vec1()?;
        let n = env.num_envs();
        if log.len() as u64 != learner.counters().frames || !log.len().is_multiple_of(n) {
            return Err(bad(format!(
                "action log of {} actions does not match {} frames on {n} envs",
                log.len(),
                learner.counters().frames
            )));
        }
        env.reset()?;
        for actions in log.chunks_exact(n) {
            env.step(actions)?;
        }
        Ok(Self {
            config: state.serial,
            learner,
            env,
            action_rng: state.action_rng,
            window: state.window,
            action_log: log,
            pretrained: state.pretrained,
            wall_offset: state.wall_s,
            started: Instant::now(),
        })
    }
}

fn check<E: VecEnv>(config: &SerialConfig, env: &E) -> Result<(), LearnerError> {
    let n = env.num_envs();
    if config.steps_per_update == 0 || !config.steps_per_update.is_multiple_of(n) {
        return Err(LearnerError::config(
            "steps_per_update",
            format!(
                "{} is not a positive multiple of the {n} envs",
                config.steps_per_update
            ),
        ));
    }
    let obs_len: usize = env.obs_shape().iter().product();
    let spec = &config.learner.spec;
    if obs_len != spec.obs_len() || env.num_actions() != spec.num_actions() {
        return Err(LearnerError::config(
            "task",
            format!(
                "env gives {obs_len}-byte observations and {} actions, the model takes {} and {}",
                env.num_actions(),
                spec.obs_len(),
                spec.num_actions()
            ),
        ));
    }
    Ok(())
}
