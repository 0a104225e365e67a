//! `demos export --format minari`: a headstart MiniGrid dataset -> a Minari dataset that
//! `minari.load_dataset` opens. Each episode is replayed (it must replay exactly, as
//! `demos verify` checks) to recover what headstart's format does not store: the
//! observation after the last action (Minari keeps T+1), the float64 rewards minigrid
//! returns, and whether the env terminated or truncated the episode.

use std::ffi::OsStr;
use std::path::Path;

use headstart_envs::bot::replay_episode;
use headstart_envs::minigrid::{ActionOrder, IMAGE_BYTES, MiniGridEnv, RngKind};
use headstart_proto::dataset::{DatasetReader, Episode};
use serde::Deserialize;
use serde_json::json;

use super::bridge::Bridge;
use crate::cmd::bad_input;
use crate::cmd::demos::dataset_error;
use crate::cmd::demos::levels::replay_settings;

/// What the bridge reports once the dataset is in place.
#[derive(Deserialize)]
struct Written {
    dataset_id: String,
    episodes: u64,
    steps: u64,
}

/// One episode as Minari stores it.
struct MinariEpisode {
    obs: Vec<u8>,
    actions: Vec<u8>,
    rewards: Vec<u8>,
    terminated: bool,
    truncated: bool,
}

pub fn run(mut reader: DatasetReader, file: &Path, out: &Path) -> anyhow::Result<()> {
    let file_name = file.display().to_string();
    let (task, rng, order) = replay_settings(&file_name, reader.metadata())?;
    if rng != RngKind::Numpy {
        return Err(bad_input(format!(
            "{file_name}: its level seeds are for the {} RNG; Minari's MiniGrid (minigrid 3.x, \
             reset(seed=s)) builds numpy-RNG levels, so each episode's seed would name another level",
            rng.name()
        )));
    }
    let dataset_id = dataset_id_of(out)?;
    let metadata = reader.metadata().clone();
    let args = [OsStr::new("write"), OsStr::new("--out"), out.as_os_str()];
    let mut bridge = Bridge::spawn(args, true)?;
    bridge.send(
        &json!({
            "dataset_id": dataset_id,
            "env_id": task.info.gym_id,
            "algorithm_name": format!("headstart {}", metadata.source.as_str()),
            "description": format!(
                "exported by headstart from {} ({}): {}",
                file.file_name().unwrap_or_default().to_string_lossy(),
                metadata.source.as_str(),
                metadata.source_detail
            ),
        }),
        &[],
    )?;
    let mut env = MiniGridEnv::new(task, rng, order);
    let bar = crate::cmd::progress::start("export", reader.num_episodes() as u64, "episodes");
    for index in 0..reader.num_episodes() {
        let episode = reader.read_episode(index).map_err(dataset_error)?;
        let minari = match to_minari(&mut env, &episode, &file_name) {
            Ok(minari) => minari,
            Err(error) => {
                bridge.abandon();
                return Err(error);
            }
        };
        bridge.send(
            &json!({
                "kind": "episode",
                "index": index,
                "seed": episode.level_seed,
                "steps": episode.len(),
                "terminated": minari.terminated,
                "truncated": minari.truncated,
            }),
            &[&minari.obs, &minari.actions, &minari.rewards],
        )?;
        crate::cmd::progress::set(index as u64 + 1, "");
    }
    drop(bar);
    bridge.send(&json!({ "kind": "end" }), &[])?;
    let written: Written = bridge.read_record()?;
    bridge.finish()?;
    println!(
        "{}",
        json!({
            "file": file_name,
            "out": out.display().to_string(),
            "dataset_id": written.dataset_id,
            "env_id": task.info.gym_id,
            "episodes": written.episodes,
            "steps": written.steps,
        })
    );
    Ok(())
}

/// Minari finds a dataset at `<root>/<dataset id>`: DIR's last two components name it
/// (`<root>/<namespace>/<name>-v<N>`), so `MINARI_DATASETS_PATH=<root>` loads it by id.
fn dataset_id_of(out: &Path) -> anyhow::Result<String> {
    let out_name = out.display();
    if out.exists() {
        return Err(bad_input(format!(
            "--out {out_name} already exists; Minari datasets are not overwritten"
        )));
    }
    let component = |path: Option<&Path>| {
        path.and_then(Path::file_name)
            .and_then(|name| name.to_str())
            .map(str::to_owned)
    };
    let name = component(Some(out)).unwrap_or_default();
    let namespace = component(out.parent()).unwrap_or_default();
    let word = |text: &str| {
        !text.is_empty()
            && text
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    };
    let versioned = name.rsplit_once("-v").is_some_and(|(stem, version)| {
        word(stem) && !version.is_empty() && version.chars().all(|c| c.is_ascii_digit())
    });
    if !versioned || !word(&namespace) {
        return Err(bad_input(format!(
            "--out {out_name}: a Minari dataset directory is <root>/<namespace>/<name>-v<N> (e.g. \
             datasets/headstart/O1Dlhb-bot-v0); its last two components become the dataset id"
        )));
    }
    Ok(format!("{namespace}/{name}"))
}

/// Replays one episode (it must match its recording exactly) and returns it as Minari
/// stores it: T+1 observations, upstream action numbers, float64 rewards, the env's end.
fn to_minari(
    env: &mut MiniGridEnv,
    episode: &Episode,
    file: &str,
) -> anyhow::Result<MinariEpisode> {
    let mismatch = replay_episode(
        env,
        episode.level_seed,
        &episode.obs,
        &episode.actions,
        &episode.rewards,
    )?;
    if let Some(mismatch) = mismatch {
        return Err(bad_input(format!(
            "{file}: episode {} (level {}) does not replay (step {}: {}); `headstart demos \
             verify` lists every such episode",
            episode.index, episode.level_seed, mismatch.step, mismatch.what
        )));
    }
    let order = env.action_order();
    env.reset(episode.level_seed)?;
    let mut minari = MinariEpisode {
        obs: Vec::with_capacity((episode.len() + 1) * IMAGE_BYTES),
        actions: Vec::with_capacity(episode.len()),
        rewards: Vec::with_capacity(episode.len() * 8),
        terminated: false,
        truncated: false,
    };
    for &action in &episode.actions {
        minari.obs.extend_from_slice(&env.image());
        let outcome = env.step(action)?;
        let upstream = order.decode(action).expect("replayed actions are valid");
        minari.actions.push(ActionOrder::Upstream.encode(upstream));
        minari
            .rewards
            .extend_from_slice(&outcome.reward.to_le_bytes());
        minari.terminated = outcome.terminated;
        minari.truncated = outcome.truncated;
    }
    minari.obs.extend_from_slice(&env.image());
    Ok(minari)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_out_directory_names_the_dataset_id() {
        let id = dataset_id_of(Path::new("/nonexistent/datasets/headstart/O1Dlhb-bot-v0"));
        assert_eq!(id.unwrap(), "headstart/O1Dlhb-bot-v0");
        for bad in [
            "/nonexistent/x/no-version",
            "/nonexistent/x/name-v",
            "/nonexistent/a b/c-v0",
            "c-v0",
        ] {
            let error = dataset_id_of(Path::new(bad)).unwrap_err().to_string();
            assert!(error.contains(bad), "{error}");
        }
    }
}
