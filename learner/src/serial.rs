//! Serial mode: one vector env and the learner in one process, no network (debugging, tests).
//!
//! Loop: optional BC pre-training; then per update { collect `steps_per_update` frames with
//! the current policy; rank the episodes that finished into the demos buffer; one PPO
//! update; `bc_batches` BC steps; one metrics row }.
//!
//! It has the service's semantics (README "Determinism"), so a sync service run with the
//! same seed, task and envs gives bit-identical weights whatever its actor split:
//! - env slot `e` samples its actions from `slot_rng(seed, e)` (what the actor owning global
//!   slot `e` uses), through the same [`Network::act_per_slot`];
//! - steps are recorded as actors record them (`truncated` only when not also terminated,
//!   V(final observation) at every time-out);
//! - BC step `k` draws from [`crate::bc::bc_sample_seed`]`(seed, k)` on a [`DemoBuffer`]
//!   (the root crate passes the buffer server's own table), which receives each update's
//!   finished episodes before that update's BC, as the server commits version v's episodes
//!   when the learner takes the rollout of version v.
//!
//! Checkpoints hold the learner state, the serial state (slot generators, episode window,
//! wall time) and the log of every action sent to the env. The [`VecEnv`] contract has no
//! snapshot, so resuming rebuilds the env from its config and replays the logged actions
//! (envs are deterministic given their config); the replay also rebuilds each update's
//! finished episodes and hands them to the demos buffer again, so a buffer refilled from the
//! same dataset ends up in the same state: the resumed run continues bit-identically.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use headstart_envs::{EpisodeRecord, VecEnv};
use headstart_policy::{Network, slot_rng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::bc::{DemoBuffer, FinishedEpisode, SeededSteps};
use crate::error::LearnerError;
use crate::learner::{Learner, LearnerConfig};
use crate::metrics::{PhaseMs, SolvedLevels, UpdateRow, finite, push_episode};
use crate::rollout::Rollout;
use headstart_proto::window::ReturnWindow;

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
    /// Each slot's action generator, as its own JSON (a `Pcg64` holds u128s).
    slot_rngs: Vec<String>,
    window: ReturnWindow,
    /// Absent in checkpoints written before the column existed.
    #[serde(default)]
    solved: SolvedLevels,
    wall_s: f64,
    pretrained: bool,
}

/// The episode each env slot is in the middle of (episodes span updates), tracked as an
/// actor tracks it.
struct SlotEpisodes {
    obs_len: usize,
    partial: Vec<FinishedEpisode>,
}

impl SlotEpisodes {
    fn new(num_envs: usize, obs_len: usize) -> Self {
        Self {
            obs_len,
            partial: vec![FinishedEpisode::default(); num_envs],
        }
    }

    /// Records the observations the next actions are taken at.
    fn observe(&mut self, obs: &[u8]) {
        for (e, episode) in self.partial.iter_mut().enumerate() {
            episode
                .observations
                .extend_from_slice(&obs[e * self.obs_len..(e + 1) * self.obs_len]);
        }
    }

    /// Records one step's actions and outcomes; moves the episodes that ended into
    /// `finished` in slot order. `levels` are the level seeds read before the step.
    fn step<E: VecEnv>(
        &mut self,
        env: &E,
        actions: &[u8],
        levels: &[u64],
        finished: &mut Vec<FinishedEpisode>,
    ) -> Result<(), LearnerError> {
        let mut ended = 0;
        for (e, episode) in self.partial.iter_mut().enumerate() {
            episode.actions.push(actions[e]);
            episode.rewards.push(env.rewards()[e]);
            let terminated = env.terminated()[e];
            let truncated = env.truncated()[e] && !terminated;
            if terminated || truncated {
                let mut done = std::mem::take(episode);
                done.level_seed = levels[e];
                done.terminated = terminated;
                done.truncated = truncated;
                finished.push(done);
                ended += 1;
            }
        }
        if env.finished_episodes().len() != ended {
            return Err(LearnerError::Rollout(format!(
                "the env reported {} finished episodes for {ended} ended slots",
                env.finished_episodes().len()
            )));
        }
        Ok(())
    }
}

/// A serial training run in progress.
pub struct SerialRun<E: VecEnv> {
    config: SerialConfig,
    learner: Learner,
    env: E,
    /// Slot `e` samples its actions from `slot_rng(seed, e)` (so BC/shuffles do not shift it).
    slot_rngs: Vec<Pcg64>,
    episodes: SlotEpisodes,
    window: ReturnWindow,
    solved: SolvedLevels,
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
        let n = env.num_envs();
        let slot_rngs = (0..n as u32)
            .map(|slot| slot_rng(config.learner.seed, slot))
            .collect();
        let learner = Learner::new(config.learner.clone(), device)?;
        Ok(Self {
            episodes: SlotEpisodes::new(n, config.learner.spec.obs_len()),
            config,
            learner,
            env,
            slot_rngs,
            window: ReturnWindow::default(),
            solved: SolvedLevels::default(),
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

    pub fn window(&self) -> &ReturnWindow {
        &self.window
    }

    /// Whether `max_frames` has been reached.
    pub fn done(&self) -> bool {
        self.learner.counters().frames >= self.config.max_frames
    }

    /// BC steps on `demos`, step `k` of the run seeded as the learner role seeds it.
    fn bc(&mut self, demos: &mut dyn DemoBuffer, steps: usize) -> Result<f64, LearnerError> {
        let first = self.learner.counters().bc_steps;
        let mut source = SeededSteps::new(demos, self.config.learner.seed, first);
        self.learner.bc_steps(&mut source, steps)
    }

    /// Runs the configured BC pre-training once (a no-op after the first call or with 0 steps).
    /// Returns the mean pre-training loss.
    pub fn pretrain(
        &mut self,
        demos: Option<&mut dyn DemoBuffer>,
    ) -> Result<Option<f64>, LearnerError> {
        let steps = self.config.learner.bc.pretrain_steps;
        if self.pretrained || steps == 0 {
            self.pretrained = true;
            return Ok(None);
        }
        let demos = demos.ok_or_else(|| {
            LearnerError::Demos(format!("pretrain_steps = {steps} needs demonstrations"))
        })?;
        let loss = self.bc(demos, steps)?;
        self.pretrained = true;
        Ok(finite(loss))
    }

    /// One update: rollout, its finished episodes into `demos`, PPO, concurrent BC; returns
    /// its metrics row, in the learner role's schema: this process is the server (its
    /// window, its demos table), the one actor (one chunk of every env's steps, never
    /// stale) and the learner.
    pub fn update(
        &mut self,
        mut demos: Option<&mut dyn DemoBuffer>,
    ) -> Result<UpdateRow, LearnerError> {
        let t0 = Instant::now();
        let num_steps = self.config.steps_per_update / self.env.num_envs();
        let version = self.learner.counters().updates;
        let mut finished = Vec::new();
        let mut records = Vec::new();
        let rollout = self.collect(num_steps, &mut finished, &mut records)?;
        self.action_log.extend_from_slice(&rollout.actions);
        for ep in &records {
            push_episode(&mut self.window, ep);
            self.solved.observe_episode(ep);
        }
        // The server commits version v's episodes when the learner takes version v's batch,
        // so they are in the table before this update's BC samples.
        if let Some(d) = demos.as_deref_mut()
            && !finished.is_empty()
        {
            d.add_online(version, finished)?;
        }
        let rollout_time = t0.elapsed();
        let ppo_since = Instant::now();
        let stats = self.learner.ppo_update(&rollout)?;
        let ppo_time = ppo_since.elapsed();
        // Concurrent imitation: bc_batches BC steps after each PPO update.
        let bc_since = Instant::now();
        let bc_batches = self.config.learner.bc.bc_batches;
        let bc_loss = match demos.as_deref_mut() {
            Some(d) if bc_batches > 0 && d.num_rows() > 0 => finite(self.bc(d, bc_batches)?),
            _ => None,
        };
        let bc_time = bc_since.elapsed();
        let c = self.learner.counters();
        Ok(UpdateRow {
            update: c.updates,
            policy_version: version,
            published: c.updates,
            frames: c.frames,
            chunks: 1,
            steps: rollout.len() as u64,
            timed_out: false,
            dropped_stale: 0,
            policy_lag_min: Some(0),
            policy_lag_avg: 0.0,
            policy_lag_max: Some(0),
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            behaviour_kl: crate::metrics::finite(stats.behaviour_kl),
            clipfrac: stats.clipfrac,
            explained_variance: finite(stats.explained_variance),
            bc_loss,
            bc_steps: c.bc_steps,
            intrinsic_mean: None,
            return_mean100: self.window.mean_return(),
            levels_solved: self.solved.len(),
            success_rate100: self.window.success_rate(),
            episodes_in_window: self.window.len() as u64,
            episodes_total: self.window.total,
            demo_rows: demos.map_or(0, |d| d.num_rows() as u64),
            actors_alive: 1,
            server_frames: c.frames,
            fps: rollout.len() as f64 / t0.elapsed().as_secs_f64(),
            wall_s: self.wall_offset + self.started.elapsed().as_secs_f64(),
            weights_sha256: self.learner.weights_sha256()?,
            backend: self.learner.backend(),
            phase_ms: PhaseMs {
                rollout_wait: rollout_time.as_secs_f64() * 1e3,
                ppo: ppo_time.as_secs_f64() * 1e3,
                bc: bc_time.as_secs_f64() * 1e3,
            },
            test_return: None,
            test_success: None,
            test_policy_version: None,
        })
    }

    /// Steps every env `num_steps` times as an actor does (`actor::collect_rollout`): one
    /// forward pass per step, slot `e`'s action from its own generator.
    fn collect(
        &mut self,
        num_steps: usize,
        finished: &mut Vec<FinishedEpisode>,
        records: &mut Vec<EpisodeRecord>,
    ) -> Result<Rollout, LearnerError> {
        let n = self.env.num_envs();
        let obs_len = self.config.learner.spec.obs_len();
        // Acting through the same host-side inference the actors build from each published
        // version, so serial and service actions agree bit for bit.
        let learner = &self.learner;
        let net = Network::for_inference(
            &self.config.learner.spec,
            &learner.params().tensor_map(),
            learner.device(),
        )?;
        let mut r = Rollout::with_capacity(num_steps, n, obs_len);
        for _ in 0..num_steps {
            let obs = self.env.observations();
            r.obs.extend_from_slice(obs);
            self.episodes.observe(obs);
            let act = net.act_per_slot(obs, &mut self.slot_rngs)?;
            let levels = self.env.level_seeds().to_vec();
            self.env.step(&act.actions)?;
            r.actions.extend_from_slice(&act.actions);
            r.log_probs.extend_from_slice(&act.log_probs);
            r.values.extend_from_slice(&act.values);
            r.rewards.extend_from_slice(self.env.rewards());
            let mut cut = Vec::new();
            for e in 0..n {
                let terminated = self.env.terminated()[e];
                let truncated = self.env.truncated()[e] && !terminated;
                r.terminated.push(terminated);
                r.truncated.push(truncated);
                if truncated {
                    cut.push(e);
                }
            }
            // V(final observation) at every time-out, as actors send it (GAE only uses it
            // with `bootstrap_on_timeout`); the env has already auto-reset those slots.
            let mut truncation_values = vec![0f32; n];
            if !cut.is_empty() {
                let values = net.values(&self.env.final_observations(&cut))?;
                for (&e, v) in cut.iter().zip(values) {
                    truncation_values[e] = v;
                }
            }
            r.truncation_values.extend_from_slice(&truncation_values);
            self.episodes
                .step(&self.env, &act.actions, &levels, finished)?;
            records.extend_from_slice(self.env.finished_episodes());
        }
        r.last_values = net.values(self.env.observations())?;
        Ok(r)
    }

    /// The whole run state as checkpoint bytes.
    pub fn checkpoint_bytes(&self) -> Result<Vec<u8>, LearnerError> {
        let bad = |e: serde_json::Error| LearnerError::Checkpoint {
            path: String::new(),
            reason: e.to_string(),
        };
        let slot_rngs = self
            .slot_rngs
            .iter()
            .map(serde_json::to_string)
            .collect::<Result<Vec<_>, _>>()
            .map_err(bad)?;
        let state = SerialState {
            serial: self.config.clone(),
            slot_rngs,
            window: self.window.clone(),
            solved: self.solved.clone(),
            wall_s: self.wall_offset + self.started.elapsed().as_secs_f64(),
            pretrained: self.pretrained,
        };
        let extra = serde_json::to_value(&state).map_err(bad)?;
        let log = Tensor::from_slice(&self.action_log, self.action_log.len(), &Device::Cpu)?;
        self.learner
            .checkpoint_bytes_with(&extra, vec![("serial/action_log".into(), log)])
    }

    /// Resumes from [`SerialRun::checkpoint_bytes`] on a freshly built `env` with the same
    /// config as the original: resets it and replays the logged actions. `demos` must hold
    /// what the original run's buffer held before its first update (the same dataset): the
    /// replayed updates' finished episodes are handed to it again, in the same order.
    pub fn resume(
        bytes: &[u8],
        mut env: E,
        device: &Device,
        mut demos: Option<&mut dyn DemoBuffer>,
    ) -> Result<Self, LearnerError> {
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
        if state.slot_rngs.len() != n {
            return Err(bad(format!(
                "{} slot generators for {n} envs",
                state.slot_rngs.len()
            )));
        }
        let slot_rngs = state
            .slot_rngs
            .iter()
            .map(|json| serde_json::from_str(json))
            .collect::<Result<Vec<Pcg64>, _>>()
            .map_err(|e| bad(format!("slot generator: {e}")))?;
        env.reset()?;
        let mut episodes = SlotEpisodes::new(n, state.serial.learner.spec.obs_len());
        let per_update = state.serial.steps_per_update;
        for (version, update) in log.chunks(per_update).enumerate() {
            let mut finished = Vec::new();
            for actions in update.chunks_exact(n) {
                episodes.observe(env.observations());
                let levels = env.level_seeds().to_vec();
                env.step(actions)?;
                episodes.step(&env, actions, &levels, &mut finished)?;
            }
            if let Some(d) = demos.as_deref_mut()
                && !finished.is_empty()
            {
                d.add_online(version as u64, finished)?;
            }
        }
        Ok(Self {
            config: state.serial,
            learner,
            env,
            slot_rngs,
            episodes,
            window: state.window,
            solved: state.solved,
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
