//! A dataset file's episodes as the `Episode` messages `headstart demos submit` streams into
//! `SubmitDemos`; the serial mode fills its copy of the demos table with the same messages,
//! in one batch, as the server applies one `SubmitDemos` call.

use headstart_proto::dataset::{DatasetMetadata, DatasetSource, Episode as DatasetEpisode};
use headstart_proto::v1::{ActionOrder, Episode, EpisodeSource, ObsDtype, ObsSpec, RngBackend};

/// The fields every episode of a dataset shares (the proto enums for its metadata strings).
pub fn episode_header(metadata: &DatasetMetadata) -> Episode {
    let rng = match metadata.rng_backend.as_str() {
        "numpy" => RngBackend::Numpy,
        "gym021" => RngBackend::Gym021,
        "procgen" => RngBackend::Procgen,
        _ => RngBackend::Unspecified,
    };
    let order = match metadata.action_order.as_str() {
        "upstream" => ActionOrder::Upstream,
        "paper" => ActionOrder::Paper,
        "procgen" => ActionOrder::Procgen,
        _ => ActionOrder::Unspecified,
    };
    let source = match metadata.source {
        DatasetSource::Bot => EpisodeSource::Bot,
        DatasetSource::Import => EpisodeSource::Import,
        DatasetSource::Online => EpisodeSource::Online,
        DatasetSource::Random => EpisodeSource::Random,
    };
    Episode {
        env_id: metadata.env_id.clone(),
        rng: rng as i32,
        action_order: order as i32,
        obs_spec: Some(ObsSpec {
            shape: metadata.obs_shape.iter().map(|&d| d as u32).collect(),
            dtype: ObsDtype::U8 as i32,
        }),
        source: source as i32,
        ..Episode::default()
    }
}

/// One dataset episode as a `SubmitDemos` message (`header` from [`episode_header`]).
pub fn demo_message(header: &Episode, episode: DatasetEpisode) -> Episode {
    Episode {
        level_seed: episode.level_seed,
        observations: episode.obs.into(),
        actions: episode.actions.into(),
        terminated: episode.episode_return > 0.0,
        rewards: episode.rewards,
        ..header.clone()
    }
}

/// The dataset metadata of a table's episodes, read from one of them (the inverse of
/// [`episode_header`]); `source_detail` is the free-text provenance.
pub fn dataset_metadata(
    episode: &Episode,
    source: DatasetSource,
    source_detail: String,
) -> Result<DatasetMetadata, String> {
    let rng = match RngBackend::try_from(episode.rng) {
        Ok(RngBackend::Numpy) => "numpy",
        Ok(RngBackend::Gym021) => "gym021",
        Ok(RngBackend::Procgen) => "procgen",
        _ => return Err(format!("episode of {} has no level RNG", episode.env_id)),
    };
    let order = match ActionOrder::try_from(episode.action_order) {
        Ok(ActionOrder::Upstream) => "upstream",
        Ok(ActionOrder::Paper) => "paper",
        Ok(ActionOrder::Procgen) => "procgen",
        _ => return Err(format!("episode of {} has no action order", episode.env_id)),
    };
    let shape = episode
        .obs_spec
        .as_ref()
        .map(|spec| spec.shape.iter().map(|&d| d as usize).collect::<Vec<_>>())
        .ok_or_else(|| format!("episode of {} has no observation spec", episode.env_id))?;
    Ok(DatasetMetadata {
        env_id: episode.env_id.clone(),
        rng_backend: rng.to_owned(),
        action_order: order.to_owned(),
        obs_shape: shape,
        num_actions: crate::validate::default_num_actions(&episode.env_id),
        source,
        source_detail,
    })
}
