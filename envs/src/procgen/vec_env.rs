//! `procgen:<game>` as a [`VecEnv`]: a [`LibenvHandle`] plus the episode bookkeeping libenv
//! leaves to the caller (returns, lengths, success, and telling a time-out from a death).

use super::game::Game;
use super::handle::{LibenvHandle, OBS_BYTES, OBS_SHAPE};
use super::options::{NUM_ACTIONS, ProcgenOptions};
use crate::{EnvError, EpisodeRecord, VecEnv};

/// A vector of Procgen games of one kind, stepped in lock-step with automatic reset.
///
/// Procgen never renders the frame an episode ends on: after a step that ends an episode,
/// the observation is already the next level's first frame (gym3's convention). So
/// [`VecEnv::final_observation`] gives, for a slot that was *truncated* (the one case a
/// learner bootstraps from), the last frame the agent acted on before the time-out step; for
/// a slot that *terminated* it gives the slot's current frame, since a terminal state's
/// value is zero and no frame is needed.
pub struct ProcgenVecEnv {
    handle: LibenvHandle,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    level_seeds: Vec<u64>,
    episode_returns: Vec<f64>,
    episode_lengths: Vec<u32>,
    finished: Vec<EpisodeRecord>,
    /// Frames of slots one step from the time limit, saved before that step.
    final_observations: Vec<u8>,
    /// Whether any step has happened since creation or the last reset (a reset right
    /// after creation would needlessly use up a level).
    stepped: bool,
}

impl ProcgenVecEnv {
    /// Creates `options.num_envs` games, already reset, with the process-wide library.
    pub fn new(options: ProcgenOptions) -> Result<ProcgenVecEnv, EnvError> {
        Ok(ProcgenVecEnv::from_handle(LibenvHandle::new(options)?))
    }

    /// `procgen:<game>` with the benchmark defaults ([`ProcgenOptions::new`]).
    pub fn from_task(task: &str, num_envs: usize) -> Result<ProcgenVecEnv, EnvError> {
        let game = Game::from_task_id(task)?;
        ProcgenVecEnv::new(ProcgenOptions::new(game, num_envs))
    }

    pub fn from_handle(handle: LibenvHandle) -> ProcgenVecEnv {
        let num = handle.num_envs();
        let level_seeds = handle
            .level_seeds()
            .iter()
            .map(|&seed| seed as u64)
            .collect();
        ProcgenVecEnv {
            handle,
            rewards: vec![0.0; num],
            terminated: vec![false; num],
            truncated: vec![false; num],
            level_seeds,
            episode_returns: vec![0.0; num],
            episode_lengths: vec![0; num],
            finished: Vec::with_capacity(num),
            final_observations: vec![0; num * OBS_BYTES],
            stepped: false,
        }
    }

    /// The underlying handle (raw rewards, `first`, info arrays).
    pub fn handle(&self) -> &LibenvHandle {
        &self.handle
    }

    /// Episode step limit of this game and mode.
    pub fn timeout(&self) -> u32 {
        self.handle.timeout()
    }

    fn clear_episodes(&mut self) {
        self.rewards.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        self.episode_returns.fill(0.0);
        self.episode_lengths.fill(0);
        self.finished.clear();
        for (seed, &current) in self.level_seeds.iter_mut().zip(self.handle.level_seeds()) {
            *seed = current as u64;
        }
    }
}

impl VecEnv for ProcgenVecEnv {
    fn num_envs(&self) -> usize {
        self.handle.num_envs()
    }

    fn obs_shape(&self) -> &[usize] {
        &OBS_SHAPE
    }

    fn num_actions(&self) -> usize {
        NUM_ACTIONS
    }

    /// Starts a new level in every slot; a no-op right after creation or a reset (libenv has
    /// already reset every game then). Unfinished episodes are dropped, not reported.
    fn reset(&mut self) -> Result<(), EnvError> {
        if self.stepped {
            self.handle.force_reset();
            self.stepped = false;
        }
        self.clear_episodes();
        Ok(())
    }

    fn step(&mut self, actions: &[u8]) -> Result<(), EnvError> {
        let timeout = self.handle.timeout();
        // Only a slot whose next step hits the time limit needs its frame kept (12 KiB,
        // once per `timeout` steps); copying every frame every step would cost more than
        // the wrapper is allowed to.
        for (slot, &length) in self.episode_lengths.iter().enumerate() {
            if length + 1 >= timeout {
                let frame = slot * OBS_BYTES..(slot + 1) * OBS_BYTES;
                self.final_observations[frame.clone()]
                    .copy_from_slice(&self.handle.observations()[frame]);
            }
        }
        self.handle.step(actions)?;
        self.stepped = true;
        self.finished.clear();
        let handle = &self.handle;
        for slot in 0..handle.num_envs() {
            let reward = handle.rewards()[slot];
            self.rewards[slot] = reward;
            self.episode_returns[slot] += f64::from(reward);
            self.episode_lengths[slot] += 1;
            self.level_seeds[slot] = handle.level_seeds()[slot] as u64;
            let ended = handle.first()[slot] != 0;
            let success = ended && handle.prev_level_complete()[slot] != 0;
            // A solved level is never a time-out, even if solved on the last allowed step.
            let truncated = ended && !success && self.episode_lengths[slot] >= timeout;
            self.truncated[slot] = truncated;
            self.terminated[slot] = ended && !truncated;
            if ended {
                self.finished.push(EpisodeRecord {
                    env_index: slot,
                    level_seed: handle.prev_level_seeds()[slot] as u64,
                    episode_return: self.episode_returns[slot],
                    length: self.episode_lengths[slot],
                    success,
                    truncated,
                });
                self.episode_returns[slot] = 0.0;
                self.episode_lengths[slot] = 0;
            }
        }
        Ok(())
    }

    fn observations(&self) -> &[u8] {
        self.handle.observations()
    }

    fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    fn level_seeds(&self) -> &[u64] {
        &self.level_seeds
    }

    fn final_observation(&self, env_index: usize) -> &[u8] {
        let frame = env_index * OBS_BYTES..(env_index + 1) * OBS_BYTES;
        if self.truncated[env_index] {
            &self.final_observations[frame]
        } else {
            &self.handle.observations()[frame]
        }
    }

    fn finished_episodes(&self) -> &[EpisodeRecord] {
        &self.finished
    }
}
