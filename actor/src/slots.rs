//! The actor's side of its env slots: global slot numbers, one action generator per slot,
//! and the episode each slot is in the middle of (episodes span rollouts).

use headstart_proto::v1::{ActionOrder, ObsDtype, ObsSpec, RngBackend};
use rand_pcg::Pcg64;

/// What the wire messages say about the envs (the `VecEnv` trait does not carry it).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvInfo {
    /// Gym id (`MiniGrid-ObstructedMaze-1Dlhb-v0`, `procgen:ninja`).
    pub env_id: String,
    pub rng: RngBackend,
    pub action_order: ActionOrder,
    pub obs_shape: Vec<u32>,
}

impl EnvInfo {
    pub fn obs_spec(&self) -> ObsSpec {
        ObsSpec {
            shape: self.obs_shape.clone(),
            dtype: ObsDtype::U8 as i32,
        }
    }

    pub fn obs_len(&self) -> usize {
        self.obs_shape.iter().map(|&d| d as usize).product()
    }
}

/// The steps of one slot's episode so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PartialEpisode {
    pub observations: Vec<u8>,
    pub actions: Vec<u8>,
    pub rewards: Vec<f32>,
}

impl PartialEpisode {
    pub fn clear(&mut self) {
        self.observations.clear();
        self.actions.clear();
        self.rewards.clear();
    }
}

/// Per-slot state carried from one rollout to the next.
pub struct Slots {
    pub info: EnvInfo,
    pub actor_id: u32,
    /// Global slot number of each local env.
    pub global: Vec<u32>,
    /// Action generator of each local env.
    pub rngs: Vec<Pcg64>,
    /// The episode each local env is in.
    pub episodes: Vec<PartialEpisode>,
    /// Sequence number of the next rollout chunk.
    pub next_sequence: u64,
}

impl Slots {
    /// `num_envs` slots numbered `first_slot..`, generators from `make_rng(slot)`.
    pub fn new(
        info: EnvInfo,
        actor_id: u32,
        first_slot: u32,
        num_envs: usize,
        make_rng: impl Fn(u32) -> Pcg64,
    ) -> Self {
        let global: Vec<u32> = (0..num_envs as u32).map(|i| first_slot + i).collect();
        Self {
            info,
            actor_id,
            rngs: global.iter().map(|&s| make_rng(s)).collect(),
            episodes: vec![PartialEpisode::default(); num_envs],
            global,
            next_sequence: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.global.len()
    }

    pub fn is_empty(&self) -> bool {
        self.global.is_empty()
    }

    /// Forgets the episodes in progress (after the env was reset).
    pub fn clear_episodes(&mut self) {
        self.episodes.iter_mut().for_each(PartialEpisode::clear);
    }
}
