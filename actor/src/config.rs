//! What an actor process is told: where the server is, which envs to run, its place in the
//! run (actor id, global env slots, seed), and its role (rollouts or evaluation).

use std::time::Duration;

use headstart_envs::minigrid::{ActionOrder, LevelSampler, RngKind, SeedRange};
use headstart_envs::procgen::DistributionMode;

use crate::error::ActorError;

pub use headstart_proto::SyncMode;

/// What the actor produces.
#[derive(Debug, Clone, PartialEq)]
pub enum Role {
    /// Rollout chunks and finished episodes on the training levels.
    Rollout {
        /// Steps per env in one chunk (the learner's steps_per_update / all envs).
        steps: usize,
        /// Stop after this many chunks were accepted (None: run until shut down).
        max_rollouts: Option<u64>,
    },
    /// Test return and success on a disjoint range of test levels, once per new version.
    Evaluator {
        test_levels: SeedRange,
        episodes_per_slot: usize,
        /// Stop after this many evaluations (None: run until shut down).
        max_evaluations: Option<u64>,
    },
}

pub use headstart_proto::client::{Backoff, ClientOptions};

#[derive(Debug, Clone, PartialEq)]
pub struct ActorConfig {
    /// `grpc://HOST:PORT` of the buffer server.
    pub server: String,
    /// Bearer token for write calls, when the server wants one, and TLS settings.
    pub client: ClientOptions,
    /// Send episodes and rollout chunks over the buffer server's shared-memory uplink
    /// (`buffer-server --shm NAME`, same host) instead of SubmitEpisodes/SubmitRollouts;
    /// connecting, heartbeats (which carry the uplink's acknowledgements) and weights stay
    /// on gRPC. None: everything over gRPC.
    pub shm: Option<String>,
    /// MiniGrid task id or alias (`O1Dlhb`), or `procgen:<game>`.
    pub task: String,
    /// Envs this process steps (K).
    pub num_envs: usize,
    pub actor_id: u32,
    /// Global slot of the first env (default `actor_id * num_envs`).
    pub first_slot: Option<u32>,
    /// Run seed: level samplers and action generators derive from (seed, global slot).
    pub seed: u64,
    /// MiniGrid level generator and action numbering.
    pub rng: RngKind,
    pub action_order: ActionOrder,
    /// MiniGrid episode time limit instead of the task's (the paper's `max_steps`).
    pub max_steps: Option<u32>,
    /// Procgen level distribution instead of libenv's default (`easy`).
    pub distribution_mode: Option<DistributionMode>,
    /// Training levels (MiniGrid seeds; Procgen `start_level`/`num_levels`).
    pub train_levels: SeedRange,
    pub mode: SyncMode,
    pub role: Role,
    pub heartbeat_interval: Duration,
    pub backoff: Backoff,
    /// Rollout actors: keep the slots' state here after every rollout, and take it up on
    /// start ([`crate::resume`]), so a restarted process goes on where this one stood.
    pub state_dir: Option<std::path::PathBuf>,
}

impl ActorConfig {
    /// A rollout actor with the paper's MiniGrid defaults (10,000 training levels, sync).
    pub fn rollout(server: &str, task: &str, num_envs: usize, actor_id: u32, seed: u64) -> Self {
        Self {
            server: server.to_owned(),
            client: ClientOptions::default(),
            shm: None,
            task: task.to_owned(),
            num_envs,
            actor_id,
            first_slot: None,
            seed,
            rng: RngKind::Numpy,
            action_order: ActionOrder::Upstream,
            max_steps: None,
            distribution_mode: None,
            train_levels: SeedRange {
                start: 0,
                count: 10_000,
            },
            mode: SyncMode::Sync,
            role: Role::Rollout {
                steps: 128,
                max_rollouts: None,
            },
            heartbeat_interval: Duration::from_secs(1),
            backoff: Backoff::default(),
            state_dir: None,
        }
    }

    /// Global slot of the first env.
    pub fn first_slot(&self) -> Result<u32, ActorError> {
        match self.first_slot {
            Some(slot) => Ok(slot),
            None => u32::try_from(self.num_envs)
                .ok()
                .and_then(|k| k.checked_mul(self.actor_id))
                .ok_or_else(|| {
                    ActorError::Config(format!(
                        "actor id {} x {} envs does not fit a u32 slot number",
                        self.actor_id, self.num_envs
                    ))
                }),
        }
    }

    /// Everything that can be checked before touching an env or the network.
    pub fn validate(&self) -> Result<(), ActorError> {
        if self.num_envs == 0 {
            return Err(ActorError::Config("envs: must be at least 1".into()));
        }
        let first = self.first_slot()?;
        if first.checked_add(self.num_envs as u32).is_none() {
            return Err(ActorError::Config(format!(
                "slots {first}+{} do not fit a u32",
                self.num_envs
            )));
        }
        crate::client::endpoint_uri(&self.server)?;
        let procgen = self.task.starts_with("procgen:");
        if procgen && self.max_steps.is_some() {
            return Err(ActorError::Config(
                "max steps: Procgen games end their own episodes; only MiniGrid tasks take one"
                    .into(),
            ));
        }
        if self.max_steps == Some(0) {
            return Err(ActorError::Config("max steps: must be at least 1".into()));
        }
        if !procgen && self.distribution_mode.is_some() {
            return Err(ActorError::Config(
                "distribution mode: only Procgen tasks have one".into(),
            ));
        }
        if let Some(name) = &self.shm {
            // The same check `buffer-server --shm` makes: a plain name, no scheme or path.
            if name.is_empty() || name.contains('/') {
                return Err(ActorError::Config(format!(
                    "shm {name:?}: expected the plain name the buffer server was given with --shm"
                )));
            }
        }
        if self.backoff.initial.is_zero() || self.backoff.max < self.backoff.initial {
            return Err(ActorError::Config(
                "backoff: initial must be > 0 and at most max".into(),
            ));
        }
        match &self.role {
            Role::Rollout { steps, .. } => {
                if *steps == 0 || u32::try_from(*steps).is_err() {
                    return Err(ActorError::Config(format!(
                        "steps: {steps} is not in 1..={}",
                        u32::MAX
                    )));
                }
            }
            Role::Evaluator {
                test_levels,
                episodes_per_slot,
                ..
            } => {
                if *episodes_per_slot == 0 {
                    return Err(ActorError::Config(
                        "evaluation episodes: must be at least 1 per env".into(),
                    ));
                }
                LevelSampler::check_disjoint(self.train_levels, *test_levels)?;
            }
        }
        Ok(())
    }

    /// The levels this actor's episodes run on.
    pub fn levels(&self) -> SeedRange {
        match &self.role {
            Role::Rollout { .. } => self.train_levels,
            Role::Evaluator { test_levels, .. } => *test_levels,
        }
    }
}
