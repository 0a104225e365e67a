//! The vector-env contract every environment family (MiniGrid, Procgen) implements, so the
//! actor, the learner's serial mode and the benchmarks drive them all the same way.
//!
//! Buffers are owned by the env and reused every step (no allocation per step in steady
//! state); slices returned here stay valid until the next `step`/`reset`.

use rand_pcg::Pcg64;

use crate::EnvError;

/// Where one slot stands between two steps, less its episode's actions: its level
/// sampler's generator (after drawing the current level) and the current level. With the
/// actions taken since that level began, [`VecEnv::restore_slot`] rebuilds the slot
/// exactly (MiniGrid is a function of the level seed and the actions).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SlotState {
    pub sampler: Pcg64,
    pub level_seed: u64,
}

/// A slot rebuilt by [`VecEnv::restore_slot`]: its episode so far, step by step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Replayed {
    /// The observation before each replayed action, concatenated.
    pub observations: Vec<u8>,
    pub rewards: Vec<f32>,
}

/// One finished episode of one env slot, reported once, right after the step that ended it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeRecord {
    /// Which slot of the vector env it ran in.
    pub env_index: usize,
    /// The level it ran on (MiniGrid: the reset seed; Procgen: `prev_level_seed`).
    pub level_seed: u64,
    /// Undiscounted sum of rewards.
    pub episode_return: f64,
    /// Number of steps taken.
    pub length: u32,
    /// Reached the goal (MiniGrid: terminated with positive reward; Procgen: `prev_level_complete`).
    pub success: bool,
    /// Ended by the time limit rather than by the task (so a learner may bootstrap).
    pub truncated: bool,
}

/// A batch of environments stepped in lock-step with automatic reset.
///
/// After `step`, `observations()` holds the first observation of the next episode for every
/// slot that finished; the observation the finished episode ended on is `final_observation`.
pub trait VecEnv {
    /// Number of env slots.
    fn num_envs(&self) -> usize;
    /// Shape of one observation (MiniGrid `[7, 7, 3]` in [x][y][c] order, Procgen `[64, 64, 3]` H, W, RGB).
    fn obs_shape(&self) -> &[usize];
    /// Number of discrete actions (MiniGrid 7, Procgen 15).
    fn num_actions(&self) -> usize;
    /// Resets every slot (levels drawn from the env's level sampler).
    fn reset(&mut self) -> Result<(), EnvError>;
    /// Steps every slot with one action each (`actions.len() == num_envs()`); actions are
    /// range-checked before anything moves, so a bad batch changes nothing.
    fn step(&mut self, actions: &[u8]) -> Result<(), EnvError>;
    /// Current observations, `num_envs * prod(obs_shape)` bytes, slot-major.
    fn observations(&self) -> &[u8];
    /// Reward of the last step per slot.
    fn rewards(&self) -> &[f32];
    /// The last step ended the episode by the task (goal reached, death, ...).
    fn terminated(&self) -> &[bool];
    /// The last step ended the episode by the time limit.
    fn truncated(&self) -> &[bool];
    /// Level of the episode each slot is currently in.
    fn level_seeds(&self) -> &[u64];
    /// The observation slot `env_index`'s episode ended on; meaningful only right after a
    /// step where that slot terminated or truncated.
    fn final_observation(&self, env_index: usize) -> &[u8];
    /// The final observations of `slots`, concatenated in that order (the batch whose
    /// values bootstrap time-outs).
    fn final_observations(&self, slots: &[usize]) -> Vec<u8> {
        let mut out = Vec::new();
        for &e in slots {
            out.extend_from_slice(self.final_observation(e));
        }
        out
    }
    /// Episodes that finished during the last step (empty most steps).
    fn finished_episodes(&self) -> &[EpisodeRecord];
    /// Each slot's [`SlotState`], for a process that must come back where it stopped;
    /// None where the env cannot be rebuilt (Procgen draws levels inside libenv).
    fn slot_states(&self) -> Option<Vec<SlotState>> {
        None
    }
    /// Puts slot `env_index` back in `state` and replays `actions` (the episode's so far,
    /// none ending it); returns what the replay observed.
    fn restore_slot(
        &mut self,
        env_index: usize,
        state: &SlotState,
        actions: &[u8],
    ) -> Result<Replayed, EnvError> {
        let _ = (env_index, state, actions);
        Err(EnvError::InvalidState(
            "this env cannot restore a slot (only MiniGrid can)".into(),
        ))
    }
}
