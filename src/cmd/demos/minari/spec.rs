//! A Minari dataset's `env_spec` (gymnasium's `EnvSpec`, as `metadata.json` stores it) ->
//! the headstart task that replays it. minigrid 3.x seeds levels through gymnasium's numpy
//! generator, which is headstart's `numpy` RNG backend, and numbers actions upstream's way.

use headstart_envs::minigrid::{NUM_ACTIONS, Task};
use serde::Deserialize;
use serde_json::Value;

use crate::cmd::bad_input;

/// Wrappers that leave MiniGrid's levels, dynamics and image untouched: `ImgObsWrapper`
/// keeps only the image (what minari's `DataCollector` can serialise).
const HARMLESS_WRAPPERS: [&str; 1] = ["ImgObsWrapper"];

/// The dataset record the bridge sends first.
#[derive(Deserialize)]
pub struct DatasetRecord {
    /// The dataset directory.
    pub dataset: String,
    pub dataset_id: Option<String>,
    pub minari_version: Option<String>,
    pub env_spec: Option<EnvSpec>,
    /// The kwargs gymnasium's registry holds for `env_spec.id` (None: not registered).
    pub registered_kwargs: Option<Value>,
    /// minari's serialised action space (a JSON string).
    pub action_space: Option<String>,
    pub total_episodes: usize,
}

#[derive(Deserialize)]
pub struct EnvSpec {
    pub id: String,
    #[serde(default)]
    pub kwargs: Value,
    pub max_episode_steps: Option<u64>,
    #[serde(default)]
    pub additional_wrappers: Vec<WrapperSpec>,
}

#[derive(Deserialize)]
pub struct WrapperSpec {
    pub name: String,
}

/// The task a dataset's episodes replay on, or a refusal naming the dataset and what in its
/// metadata does not map.
pub fn task_of(record: &DatasetRecord) -> anyhow::Result<Task> {
    let dataset = &record.dataset;
    let Some(spec) = &record.env_spec else {
        return Err(bad_input(format!(
            "{dataset}: metadata.json has no env_spec, so the task its levels came from is unknown"
        )));
    };
    let task = Task::from_id(&spec.id).map_err(|error| {
        bad_input(format!(
            "{dataset}: env_spec id {:?} is not a MiniGrid task headstart replays ({error})",
            spec.id
        ))
    })?;
    if let Some(registered) = &record.registered_kwargs
        && normalized(&spec.kwargs) != normalized(registered)
    {
        return Err(bad_input(format!(
            "{dataset}: env_spec kwargs {} differ from {}'s registration {registered}: headstart \
             replays the registered task only",
            spec.kwargs, spec.id
        )));
    }
    if let Some(wrapper) = spec
        .additional_wrappers
        .iter()
        .find(|w| !HARMLESS_WRAPPERS.contains(&w.name.as_str()))
    {
        return Err(bad_input(format!(
            "{dataset}: env_spec wraps {} in {}, which may change its observations or dynamics \
             (only {HARMLESS_WRAPPERS:?} map onto headstart's MiniGrid)",
            spec.id, wrapper.name
        )));
    }
    if let Some(limit) = spec.max_episode_steps
        && limit != u64::from(task.max_steps)
    {
        return Err(bad_input(format!(
            "{dataset}: env_spec max_episode_steps {limit} differs from {}'s own limit of {} \
             steps, so episodes would end elsewhere than headstart's",
            spec.id, task.max_steps
        )));
    }
    check_action_space(dataset, record.action_space.as_deref())?;
    Ok(task)
}

/// kwargs as a JSON object (`null` and `{}` mean the same: the defaults).
fn normalized(kwargs: &Value) -> Value {
    match kwargs {
        Value::Null => Value::Object(Default::default()),
        other => other.clone(),
    }
}

/// MiniGrid's `Discrete(7)` starting at 0.
fn check_action_space(dataset: &str, space: Option<&str>) -> anyhow::Result<()> {
    let parsed: Option<Value> = space.and_then(|text| serde_json::from_str(text).ok());
    let discrete = parsed.as_ref().is_some_and(|space| {
        space["type"] == "Discrete"
            && space["n"] == NUM_ACTIONS as u64
            && space.get("start").is_none_or(|start| start == 0)
    });
    if !discrete {
        return Err(bad_input(format!(
            "{dataset}: action_space {} is not MiniGrid's Discrete({NUM_ACTIONS})",
            space.unwrap_or("(missing)")
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(env_spec: Value, action_space: &str) -> DatasetRecord {
        DatasetRecord {
            dataset: "d".into(),
            dataset_id: None,
            minari_version: None,
            env_spec: serde_json::from_value(env_spec).unwrap(),
            registered_kwargs: Some(serde_json::json!({"size": 5})),
            action_space: Some(action_space.into()),
            total_episodes: 0,
        }
    }

    const DISCRETE7: &str = r#"{"type": "Discrete", "dtype": "int64", "start": 0, "n": 7}"#;

    #[test]
    fn a_collected_doorkey_spec_maps_and_others_are_refused_by_name() {
        let good = serde_json::json!({"id": "MiniGrid-DoorKey-5x5-v0", "kwargs": {"size": 5},
            "max_episode_steps": null, "additional_wrappers": [{"name": "ImgObsWrapper"}]});
        assert_eq!(
            task_of(&record(good.clone(), DISCRETE7))
                .unwrap()
                .info
                .gym_id,
            "MiniGrid-DoorKey-5x5-v0"
        );
        let mut resized = good.clone();
        resized["kwargs"]["size"] = 6.into();
        let mut wrapped = good.clone();
        wrapped["additional_wrappers"][0]["name"] = "FullyObsWrapper".into();
        let mut limited = good.clone();
        limited["max_episode_steps"] = 10.into();
        let mut other = good.clone();
        other["id"] = "CartPole-v1".into();
        for (spec, space, needle) in [
            (resized, DISCRETE7, "kwargs"),
            (wrapped, DISCRETE7, "FullyObsWrapper"),
            (limited, DISCRETE7, "max_episode_steps 10"),
            (other, DISCRETE7, "CartPole-v1"),
            (good, r#"{"type": "Discrete", "n": 3}"#, "action_space"),
        ] {
            let error = task_of(&record(spec, space)).unwrap_err().to_string();
            assert!(
                error.starts_with("d: ") && error.contains(needle),
                "{error}"
            );
        }
    }
}
