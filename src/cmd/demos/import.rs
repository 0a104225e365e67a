//! `demos import-npy`: the paper's ranking-buffer `.npy` (docs/METHOD.md 4) -> a dataset.
//! Complete episodes are kept in episode-index order; episodes the buffer kept only part
//! of (row-level truncation) cannot be replayed, so they are dropped and listed.

use std::path::PathBuf;

use clap::Args;
use headstart_envs::minigrid::NUM_ACTIONS;
use headstart_proto::dataset::paper_buffer::read_paper_buffer;
use headstart_proto::dataset::{DatasetMetadata, DatasetSource, DatasetWriter, EpisodeRef};
use serde_json::json;

use super::dataset_error;
use super::levels::{parse_action_order, parse_rng, parse_task};

#[derive(Args)]
pub struct ImportArgs {
    /// The paper's `*_episodes_ranking_buffer.npy`.
    pub file: PathBuf,
    /// Task the buffer was collected on (O1Dlhb, O2Dlh, MN7S8, MN12S10 or a gym id).
    #[arg(long)]
    pub task: String,
    /// Output dataset (.safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// Level RNG of the buffer's level seeds; the paper's files use gym021.
    #[arg(long, default_value = "gym021")]
    pub rng: String,
    /// Action numbering of the buffer; the paper's files use paper (3 toggle, 4 pickup, 5 drop).
    #[arg(long, default_value = "paper")]
    pub action_order: String,
}

pub fn run(args: &ImportArgs) -> anyhow::Result<()> {
    let task = parse_task(&args.task)?;
    let rng = parse_rng(&args.rng)?;
    let order = parse_action_order(&args.action_order)?;
    let buffer = read_paper_buffer(&args.file).map_err(dataset_error)?;
    let file_name = args
        .file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let metadata = DatasetMetadata {
        env_id: task.info.gym_id.to_owned(),
        rng_backend: rng.name().to_owned(),
        action_order: order.name().to_owned(),
        obs_shape: vec![7, 7, 3],
        num_actions: NUM_ACTIONS as u32,
        source: DatasetSource::Import,
        source_detail: format!(
            "paper ranking buffer {file_name}: {} rows, {} complete episodes, {} partial episodes dropped",
            buffer.rows,
            buffer.episodes.len(),
            buffer.partial.len()
        ),
    };
    let mut writer = DatasetWriter::create(&args.out, metadata).map_err(dataset_error)?;
    for episode in &buffer.episodes {
        writer
            .write_episode(EpisodeRef::from(episode))
            .map_err(dataset_error)?;
    }
    let written = writer.finish().map_err(dataset_error)?;
    println!(
        "{}",
        json!({
            "file": args.file.display().to_string(),
            "out": args.out.display().to_string(),
            "rows": buffer.rows,
            "episodes": written.num_episodes,
            "steps": written.num_steps,
            "episode_indices": buffer.episodes.iter().map(|e| e.episode_idx).collect::<Vec<_>>(),
            "partial_episodes_dropped": buffer.partial.iter().map(|p| json!({
                "episode_idx": p.episode_idx, "rows": p.rows, "reason": p.reason,
            })).collect::<Vec<_>>(),
        })
    );
    Ok(())
}
