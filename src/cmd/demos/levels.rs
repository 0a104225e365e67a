//! Parsing the options every demos subcommand shares: task, RNG backend, action order, levels.

use std::ops::Range;

use headstart_envs::minigrid::{ActionOrder, RngKind, Task};
use headstart_proto::dataset::DatasetMetadata;

use crate::cmd::bad_input;

pub fn parse_task(id: &str) -> anyhow::Result<Task> {
    Task::from_id(id).map_err(|e| bad_input(format!("--task: {e}")))
}

pub fn parse_rng(text: &str) -> anyhow::Result<RngKind> {
    text.parse().map_err(|e| bad_input(format!("--rng: {e}")))
}

pub fn parse_action_order(text: &str) -> anyhow::Result<ActionOrder> {
    text.parse()
        .map_err(|e| bad_input(format!("--action-order: {e}")))
}

/// `--levels A..B` (half-open, like the paper's seed range 0..10000).
pub fn parse_levels(text: &str) -> anyhow::Result<Range<u64>> {
    let levels = crate::cmd::parse_levels("--levels", text)?;
    Ok(levels.start..levels.end())
}

/// The env settings a dataset was recorded with, for replaying it. Anything this build
/// cannot replay (a Procgen dataset, an unknown RNG name) is reported against the file.
pub fn replay_settings(
    file: &str,
    metadata: &DatasetMetadata,
) -> anyhow::Result<(Task, RngKind, ActionOrder)> {
    let task = Task::from_id(&metadata.env_id).map_err(|e| {
        bad_input(format!(
            "{file}: cannot replay env_id {:?}: {e}",
            metadata.env_id
        ))
    })?;
    let rng = metadata.rng_backend.parse().map_err(|e| {
        bad_input(format!(
            "{file}: cannot replay rng_backend {:?}: {e}",
            metadata.rng_backend
        ))
    })?;
    let order = metadata.action_order.parse().map_err(|e| {
        bad_input(format!(
            "{file}: cannot replay action_order {:?}: {e}",
            metadata.action_order
        ))
    })?;
    if metadata.obs_shape != [7, 7, 3] {
        return Err(bad_input(format!(
            "{file}: obs_shape {:?} is not MiniGrid's [7, 7, 3]",
            metadata.obs_shape
        )));
    }
    Ok((task, rng, order))
}
