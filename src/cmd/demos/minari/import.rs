//! `demos import-minari`: a MiniGrid dataset in Minari's format -> a headstart dataset.
//! The bridge reads it with the real minari package and sends each episode's image
//! observations (the T+1th, after the last action, is not kept), actions and rewards; here
//! they are checked against the task and written with the dataset writer.

use std::path::PathBuf;

use clap::Args;
use headstart_envs::minigrid::{ActionOrder, IMAGE_BYTES, NUM_ACTIONS, RngKind};
use headstart_proto::dataset::{DatasetMetadata, DatasetSource, DatasetWriter, EpisodeRef};
use serde::Deserialize;
use serde_json::json;

use super::bridge::Bridge;
use super::spec::{DatasetRecord, task_of};
use crate::cmd::bad_input;
use crate::cmd::demos::dataset_error;

#[derive(Args)]
pub struct ImportMinariArgs {
    /// A Minari dataset directory (`.../<name>-v0`, holding `data/`), or a dataset id
    /// (`namespace/name-v0`) under `MINARI_DATASETS_PATH` (default `~/.minari/datasets`).
    pub dataset: String,
    /// Output dataset (.safetensors).
    #[arg(long)]
    pub out: PathBuf,
}

/// One episode's record; its arrays follow it on the pipe.
#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
enum Record {
    Episode {
        id: u64,
        seed: Option<u64>,
        steps: usize,
        terminated: bool,
        truncated: bool,
    },
    End,
}

pub fn run(args: &ImportMinariArgs) -> anyhow::Result<()> {
    let mut bridge = Bridge::spawn(["read", args.dataset.as_str()], false)?;
    let header: DatasetRecord = bridge.read_record()?;
    let task = task_of(&header)?;
    let dataset = header.dataset.clone();
    let metadata = DatasetMetadata {
        env_id: task.info.gym_id.to_owned(),
        // minigrid 3.x: reset(seed=s) seeds gymnasium's numpy generator; upstream actions.
        rng_backend: RngKind::Numpy.name().to_owned(),
        action_order: ActionOrder::Upstream.name().to_owned(),
        obs_shape: vec![7, 7, 3],
        num_actions: NUM_ACTIONS as u32,
        source: DatasetSource::Import,
        source_detail: format!(
            "Minari dataset {} ({dataset}, minari {}): {} episodes",
            header.dataset_id.as_deref().unwrap_or("without an id"),
            header.minari_version.as_deref().unwrap_or("?"),
            header.total_episodes
        ),
    };
    let mut writer = DatasetWriter::create(&args.out, metadata).map_err(dataset_error)?;
    let mut unfinished = Vec::new();
    let bar = crate::cmd::progress::start("import", header.total_episodes as u64, "episodes");
    loop {
        let (id, seed, steps, ended) = match bridge.read_record()? {
            Record::End => break,
            Record::Episode {
                id,
                seed,
                steps,
                terminated,
                truncated,
            } => (id, seed, steps, terminated || truncated),
        };
        let obs = bridge.read_bytes(steps * IMAGE_BYTES)?;
        let actions = bridge.read_bytes(steps)?;
        let rewards: Vec<f32> = bridge
            .read_bytes(steps * 4)?
            .chunks_exact(4)
            .map(|bytes| f32::from_le_bytes(bytes.try_into().expect("4 bytes")))
            .collect();
        let Some(level_seed) = seed else {
            bridge.abandon();
            return Err(bad_input(format!(
                "{dataset}: episode {id}: no seed attribute, so its level cannot be regenerated \
                 (collect with DataCollector's default autoseed or env.reset(seed=...))"
            )));
        };
        crate::cmd::progress::advance(format!("{} unfinished", unfinished.len()));
        if !ended {
            // Stopped by its recorder before the env ended it: replay could not check its end.
            unfinished.push(id);
            continue;
        }
        writer
            .write_episode(EpisodeRef {
                level_seed,
                obs: &obs,
                actions: &actions,
                rewards: &rewards,
            })
            .map_err(dataset_error)?;
    }
    drop(bar);
    bridge.finish()?;
    let written = writer.finish().map_err(dataset_error)?;
    println!(
        "{}",
        json!({
            "dataset": dataset,
            "dataset_id": header.dataset_id,
            "out": args.out.display().to_string(),
            "env_id": task.info.gym_id,
            "rng_backend": RngKind::Numpy.name(),
            "episodes": written.num_episodes,
            "steps": written.num_steps,
            "unfinished_episodes_dropped": unfinished,
        })
    );
    Ok(())
}
