//! [`VecEnv`] over MiniGrid: lock-step slots with auto-reset onto sampled levels, episode
//! bookkeeping, and no allocation per step once running.

use super::action::{ActionOrder, NUM_ACTIONS};
use super::env::MiniGridEnv;
use super::observation::{IMAGE_BYTES, VIEW_SIZE};
use super::rng::RngKind;
use super::sampler::{LevelSampler, SeedRange};
use super::task::Task;
use crate::{EnvError, EpisodeRecord, Replayed, SlotState, VecEnv};

/// How to build a [`MiniGridVecEnv`].
#[derive(Debug, Clone, Copy)]
pub struct VecEnvConfig {
    pub task: Task,
    pub rng_kind: RngKind,
    pub action_order: ActionOrder,
    pub num_envs: usize,
    /// Levels episodes are drawn from.
    pub levels: SeedRange,
    /// Seeds the level samplers.
    pub sampler_seed: u64,
    /// Index of the first slot (so several vector envs can share one sampler seed without
    /// sharing streams, e.g. one per thread).
    pub first_slot: usize,
}

struct Slot {
    env: MiniGridEnv,
    sampler: LevelSampler,
    level_seed: u64,
    episode_return: f64,
    length: u32,
}

pub struct MiniGridVecEnv {
    slots: Vec<Slot>,
    observations: Vec<u8>,
    final_observations: Vec<u8>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    level_seeds: Vec<u64>,
    finished: Vec<EpisodeRecord>,
    action_order: ActionOrder,
}

const OBS_SHAPE: [usize; 3] = [VIEW_SIZE, VIEW_SIZE, 3];

impl MiniGridVecEnv {
    pub fn new(config: VecEnvConfig) -> Result<Self, EnvError> {
        if config.num_envs == 0 {
            return Err(EnvError::InvalidOption {
                name: "num_envs".into(),
                reason: "must be at least 1".into(),
            });
        }
        let slots = (0..config.num_envs)
            .map(|i| Slot {
                env: MiniGridEnv::new(config.task, config.rng_kind, config.action_order),
                sampler: LevelSampler::new(
                    config.levels,
                    config.sampler_seed,
                    config.first_slot + i,
                ),
                level_seed: 0,
                episode_return: 0.0,
                length: 0,
            })
            .collect();
        let n = config.num_envs;
        Ok(Self {
            slots,
            observations: vec![0; n * IMAGE_BYTES],
            final_observations: vec![0; n * IMAGE_BYTES],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            level_seeds: vec![0; n],
            finished: Vec::with_capacity(n),
            action_order: config.action_order,
        })
    }

    /// The env in slot `index` (read access to its full level state).
    pub fn env(&self, index: usize) -> Option<&MiniGridEnv> {
        self.slots.get(index).map(|slot| &slot.env)
    }

    fn begin_episode(slot: &mut Slot, observation: &mut [u8]) -> Result<(), EnvError> {
        slot.level_seed = slot.sampler.sample();
        slot.env.reset(slot.level_seed)?;
        slot.episode_return = 0.0;
        slot.length = 0;
        let image: &mut [u8; IMAGE_BYTES] = observation.try_into().expect("slot-sized chunk");
        slot.env.write_image(image);
        Ok(())
    }
}

impl VecEnv for MiniGridVecEnv {
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    fn obs_shape(&self) -> &[usize] {
        &OBS_SHAPE
    }

    fn num_actions(&self) -> usize {
        NUM_ACTIONS
    }

    fn reset(&mut self) -> Result<(), EnvError> {
        self.finished.clear();
        for (i, (slot, observation)) in self
            .slots
            .iter_mut()
            .zip(self.observations.chunks_exact_mut(IMAGE_BYTES))
            .enumerate()
        {
            Self::begin_episode(slot, observation)?;
            self.level_seeds[i] = slot.level_seed;
        }
        self.rewards.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        Ok(())
    }

    fn step(&mut self, actions: &[u8]) -> Result<(), EnvError> {
        if actions.len() != self.slots.len() {
            return Err(EnvError::WrongActionCount {
                expected: self.slots.len(),
                got: actions.len(),
            });
        }
        if let Some((env_index, &action)) = actions
            .iter()
            .enumerate()
            .find(|&(_, &a)| usize::from(a) >= NUM_ACTIONS)
        {
            return Err(EnvError::ActionOutOfRange {
                env_index,
                action,
                num_actions: NUM_ACTIONS,
            });
        }
        self.finished.clear();
        let chunks = self
            .observations
            .chunks_exact_mut(IMAGE_BYTES)
            .zip(self.final_observations.chunks_exact_mut(IMAGE_BYTES));
        for (i, ((slot, &action), (observation, final_observation))) in
            self.slots.iter_mut().zip(actions).zip(chunks).enumerate()
        {
            let action = self
                .action_order
                .decode(action)
                .expect("range-checked above");
            let outcome = slot.env.step_action(action);
            slot.episode_return += outcome.reward;
            slot.length += 1;
            self.rewards[i] = outcome.reward as f32;
            self.terminated[i] = outcome.terminated;
            self.truncated[i] = outcome.truncated;
            if outcome.terminated || outcome.truncated {
                let image: &mut [u8; IMAGE_BYTES] =
                    final_observation.try_into().expect("slot-sized chunk");
                slot.env.write_image(image);
                self.finished.push(EpisodeRecord {
                    env_index: i,
                    level_seed: slot.level_seed,
                    episode_return: slot.episode_return,
                    length: slot.length,
                    success: outcome.terminated && outcome.reward > 0.0,
                    truncated: outcome.truncated && !outcome.terminated,
                });
                Self::begin_episode(slot, observation)?;
                self.level_seeds[i] = slot.level_seed;
            } else {
                let image: &mut [u8; IMAGE_BYTES] =
                    observation.try_into().expect("slot-sized chunk");
                slot.env.write_image(image);
            }
        }
        Ok(())
    }

    fn observations(&self) -> &[u8] {
        &self.observations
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
        let start = env_index * IMAGE_BYTES;
        &self.final_observations[start..start + IMAGE_BYTES]
    }

    fn finished_episodes(&self) -> &[EpisodeRecord] {
        &self.finished
    }

    fn slot_states(&self) -> Option<Vec<SlotState>> {
        Some(
            self.slots
                .iter()
                .map(|slot| SlotState {
                    sampler: slot.sampler.generator().clone(),
                    level_seed: slot.level_seed,
                })
                .collect(),
        )
    }

    fn restore_slot(
        &mut self,
        env_index: usize,
        state: &SlotState,
        actions: &[u8],
    ) -> Result<Replayed, EnvError> {
        let count = self.slots.len();
        let slot = self
            .slots
            .get_mut(env_index)
            .ok_or_else(|| EnvError::InvalidState(format!("slot {env_index} of {count} envs")))?;
        if !slot.sampler.range().contains(state.level_seed) {
            return Err(EnvError::InvalidState(format!(
                "slot {env_index}: level {} is outside the training levels",
                state.level_seed
            )));
        }
        slot.sampler.set_generator(state.sampler.clone());
        slot.level_seed = state.level_seed;
        slot.env.reset(state.level_seed)?;
        slot.episode_return = 0.0;
        slot.length = 0;
        let mut replayed = Replayed {
            observations: Vec::with_capacity(actions.len() * IMAGE_BYTES),
            rewards: Vec::with_capacity(actions.len()),
        };
        let mut image = [0u8; IMAGE_BYTES];
        for (step, &code) in actions.iter().enumerate() {
            let action = self.action_order.decode(code).ok_or_else(|| {
                EnvError::InvalidState(format!(
                    "slot {env_index}, step {step}: action {code} is out of range"
                ))
            })?;
            slot.env.write_image(&mut image);
            replayed.observations.extend_from_slice(&image);
            let outcome = slot.env.step_action(action);
            if outcome.terminated || outcome.truncated {
                return Err(EnvError::InvalidState(format!(
                    "slot {env_index}, step {step}: the replayed episode ends there, before its last action"
                )));
            }
            slot.episode_return += outcome.reward;
            slot.length += 1;
            replayed.rewards.push(outcome.reward as f32);
        }
        let start = env_index * IMAGE_BYTES;
        let observation: &mut [u8; IMAGE_BYTES] = (&mut self.observations
            [start..start + IMAGE_BYTES])
            .try_into()
            .expect("slot-sized chunk");
        slot.env.write_image(observation);
        self.level_seeds[env_index] = state.level_seed;
        self.rewards[env_index] = 0.0;
        self.terminated[env_index] = false;
        self.truncated[env_index] = false;
        Ok(replayed)
    }
}
