//! Shared by the MiniGrid conformance tests: replays one reference record (written by
//! scripts/python/minigrid_conformance.py from the real minigrid 3.2.0) through the Rust env
//! and reports the first difference.

use std::path::PathBuf;

use headstart_envs::minigrid::digest::{level_digest, step_digest};
use headstart_envs::minigrid::{ActionOrder, MiniGridEnv, RngKind, Task};
use serde_json::Value;

pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("envs/ sits in the workspace")
        .to_path_buf()
}

fn field<'a>(value: &'a Value, key: &str) -> Result<&'a Value, String> {
    value
        .get(key)
        .ok_or_else(|| format!("record has no field {key:?}"))
}

fn text<'a>(value: &'a Value, key: &str) -> Result<&'a str, String> {
    field(value, key)?
        .as_str()
        .ok_or_else(|| format!("field {key:?} is not a string"))
}

fn number(value: &Value, key: &str) -> Result<u64, String> {
    field(value, key)?
        .as_u64()
        .ok_or_else(|| format!("field {key:?} is not an unsigned integer"))
}

fn flag(value: &Value, key: &str) -> Result<bool, String> {
    field(value, key)?
        .as_bool()
        .ok_or_else(|| format!("field {key:?} is not a bool"))
}

/// Replays a level record (reset(seed), episode, reset(), episode); returns the number of
/// steps compared, or where the Rust env first differs from Python.
pub fn replay_record(record: &Value) -> Result<usize, String> {
    let task_id = text(record, "task")?;
    let task = Task::from_id(task_id).map_err(|e| e.to_string())?;
    let rng: RngKind = text(record, "rng")?
        .parse()
        .map_err(|e: headstart_envs::EnvError| e.to_string())?;
    let order: ActionOrder = text(record, "action_order")?
        .parse()
        .map_err(|e: headstart_envs::EnvError| e.to_string())?;
    let seed = number(record, "seed")?;
    let here = |what: String| format!("{task_id} rng={rng} seed={seed}: {what}");
    if number(record, "max_steps")? != u64::from(task.max_steps) {
        return Err(here(format!(
            "max_steps {} vs Python {}",
            task.max_steps, record["max_steps"]
        )));
    }

    let mut env = MiniGridEnv::new(task, rng, order);
    let mut steps = 0;
    let episodes = field(record, "episodes")?
        .as_array()
        .ok_or("episodes is not a list")?;
    for (k, episode) in episodes.iter().enumerate() {
        let here = |what: String| here(format!("episode {k}: {what}"));
        if k == 0 {
            env.reset(seed)
        } else {
            env.reset_unseeded()
        }
        .map_err(|e| here(e.to_string()))?;
        if level_digest(&env) != text(episode, "level")? {
            let (x, y) = env.agent_pos();
            return Err(here(format!(
                "generated level differs (Rust agent ({x}, {y}) dir {}, Python {})",
                env.agent_dir(),
                episode["agent"]
            )));
        }
        let image = hex::encode(env.image());
        if image != text(episode, "image")?
            || u64::from(env.agent_dir()) != number(episode, "direction")?
        {
            return Err(here("reset observation differs".into()));
        }
        let actions = text(episode, "actions")?.as_bytes();
        let digests = text(episode, "steps")?;
        let full_images = field(episode, "full_images")?
            .as_array()
            .ok_or("full_images is not a list")?;
        let final_record = field(episode, "final")?;
        let mut last = None;
        for (i, &symbol) in actions.iter().enumerate() {
            let action = symbol.wrapping_sub(b'0');
            let outcome = env
                .step(action)
                .map_err(|e| here(format!("step {i}: {e}")))?;
            let image = env.image();
            if let Some(expected) = full_images.get(i).and_then(Value::as_str)
                && hex::encode(image) != expected
            {
                return Err(here(format!(
                    "step {} (action {action}): image differs",
                    i + 1
                )));
            }
            let digest = step_digest(&image, env.agent_dir(), &outcome);
            if digests.get(i * 8..i * 8 + 8) != Some(digest.as_str()) {
                return Err(here(format!(
                    "step {} (action {action}): obs/reward/flags differ (Rust reward {} terminated {} truncated {})",
                    i + 1,
                    outcome.reward,
                    outcome.terminated,
                    outcome.truncated
                )));
            }
            last = Some((outcome, image));
            steps += 1;
        }
        let (outcome, image) = last.ok_or_else(|| here("episode has no steps".into()))?;
        let bits = hex::encode(outcome.reward.to_le_bytes());
        if bits != text(final_record, "reward_bits")?
            || outcome.terminated != flag(final_record, "terminated")?
            || outcome.truncated != flag(final_record, "truncated")?
            || actions.len() as u64 != number(final_record, "length")?
            || hex::encode(image) != text(final_record, "image")?
        {
            return Err(here(format!(
                "final step differs (Rust reward {})",
                outcome.reward
            )));
        }
    }
    Ok(steps)
}
