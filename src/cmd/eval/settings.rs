//! The env an evaluation plays: the task and the settings its levels depend on, as flags
//! ([`EnvFlags`]) and checked ([`EnvSettings`]), and the episodes played on it.

use clap::Args;
use headstart_actor::{
    ActionChoice, ActorConfig, EpisodeResult, Policy, build_level_env, evaluate_levels,
};
use headstart_envs::minigrid::{ActionOrder, RngKind, Task};
use headstart_envs::procgen::{DistributionMode, Game};

use crate::cmd::bad_input;

/// Episodes played at once (one batched forward pass per step over all of them); the
/// results do not depend on it.
const PARALLEL_EPISODES: usize = 16;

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
    pub(super) fn check_fits(&self, policy: &Policy, source: &str) -> anyhow::Result<()> {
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

    /// Plays one episode per entry of `levels` (see the doc of the `eval` module).
    pub(super) fn play(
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
