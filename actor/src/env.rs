//! Building the actor's vector env from its config: MiniGrid natively, Procgen through its
//! `libenv.so`.

use headstart_envs::VecEnv;
use headstart_envs::minigrid::{self, MiniGridVecEnv, RngKind, SeedRange, Task, VecEnvConfig};
use headstart_envs::procgen::{Game, ProcgenOptions, ProcgenVecEnv};
use headstart_proto::v1::{ActionOrder as WireActionOrder, RngBackend};

use crate::config::{ActorConfig, Role};
use crate::error::ActorError;
use crate::slots::EnvInfo;

/// A vector env the actor can move onto a blocking thread.
pub type BoxedEnv = Box<dyn VecEnv + Send>;

/// The seed of libenv's level stream for the handle whose first global slot is
/// `first_slot`: distinct per slot, and at most `i32::MAX`, the largest libenv takes (its
/// option is a C int). The top bit is cleared: a seed that kept it was refused, so no run
/// that worked before sees another seed.
fn procgen_rand_seed(seed: u64, first_slot: u32) -> u32 {
    ((seed as u32) ^ first_slot.wrapping_mul(0x9e37_79b9)) & 0x7fff_ffff
}

/// The env of `config` (not yet reset) and what the wire messages say about it.
pub fn build_env(config: &ActorConfig) -> Result<(BoxedEnv, EnvInfo), ActorError> {
    let levels = config.levels();
    let first_slot = config.first_slot()?;
    if config.task.starts_with("procgen:") {
        let game = Game::from_task_id(&config.task).map_err(headstart_envs::EnvError::from)?;
        let mut options = ProcgenOptions::new(game, config.num_envs);
        if let Some(mode) = config.distribution_mode {
            options.distribution_mode = mode;
        }
        options.start_level = u32::try_from(levels.start)
            .map_err(|_| ActorError::Config(format!("level {} is past u32", levels.start)))?;
        options.num_levels = u32::try_from(levels.count)
            .map_err(|_| ActorError::Config(format!("{} levels is past u32", levels.count)))?;
        // Procgen draws levels inside libenv: one stream per handle, seeded per actor.
        options.rand_seed = procgen_rand_seed(config.seed, first_slot);
        let env = ProcgenVecEnv::new(options)?;
        let info = EnvInfo {
            env_id: format!("procgen:{}", game.name()),
            rng: RngBackend::Procgen,
            action_order: WireActionOrder::Procgen,
            obs_shape: shape(env.obs_shape()),
        };
        return Ok((Box::new(env), info));
    }
    let mut task = Task::from_id(&config.task)?;
    if let Some(max_steps) = config.max_steps {
        task = task.with_max_steps(max_steps)?;
    }
    let env = MiniGridVecEnv::new(VecEnvConfig {
        task,
        rng_kind: config.rng,
        action_order: config.action_order,
        num_envs: config.num_envs,
        levels,
        sampler_seed: config.seed,
        first_slot: first_slot as usize,
    })?;
    let info = EnvInfo {
        env_id: task.info.gym_id.to_owned(),
        rng: match config.rng {
            RngKind::Numpy => RngBackend::Numpy,
            RngKind::Gym021 => RngBackend::Gym021,
        },
        action_order: match config.action_order {
            minigrid::ActionOrder::Upstream => WireActionOrder::Upstream,
            minigrid::ActionOrder::Paper => WireActionOrder::Paper,
        },
        obs_shape: shape(env.obs_shape()),
    };
    Ok((Box::new(env), info))
}

/// A one-slot env of `config`'s task and env settings that plays `level` in every episode
/// (MiniGrid: a level range of that one seed; Procgen: `start_level = level`,
/// `num_levels = 1`), for evaluations that fix each episode's level
/// ([`crate::evaluate::evaluate_levels`]). `config`'s envs, slots and role do not matter.
pub fn build_level_env(config: &ActorConfig, level: u64) -> Result<BoxedEnv, ActorError> {
    let mut one = config.clone();
    one.num_envs = 1;
    one.first_slot = Some(0);
    one.train_levels = SeedRange::new(level, 1)?;
    one.role = Role::Rollout {
        steps: 1,
        max_rollouts: None,
    };
    Ok(build_env(&one)?.0)
}

fn shape(dims: &[usize]) -> Vec<u32> {
    dims.iter().map(|&d| d as u32).collect()
}

#[cfg(test)]
mod tests {
    use super::procgen_rand_seed;

    #[test]
    fn procgen_level_stream_seeds_fit_libenv_and_differ_per_slot() {
        let mut seen = std::collections::HashSet::new();
        for first_slot in 0..4096 {
            let seed = procgen_rand_seed(7, first_slot);
            assert!(seed <= i32::MAX as u32, "slot {first_slot}: {seed}");
            assert!(seen.insert(seed), "slot {first_slot} repeats a seed");
        }
        // Seeds libenv took before the mask (top bit clear) are unchanged.
        for first_slot in 0..4096u32 {
            let unmasked = 7 ^ first_slot.wrapping_mul(0x9e37_79b9);
            if unmasked <= i32::MAX as u32 {
                assert_eq!(procgen_rand_seed(7, first_slot), unmasked);
            }
        }
    }
}
