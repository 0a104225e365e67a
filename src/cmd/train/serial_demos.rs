//! The serial run's demos table: the buffer server's own table type in this process,
//! filled from a dataset as one `SubmitDemos` fills the server, and fed each update's
//! finished episodes in the server's canonical order.

use std::path::Path;

use headstart_buffer_server::config::DemosConfig;
use headstart_buffer_server::demos::dataset::{demo_message, episode_header};
use headstart_buffer_server::demos::{DemoTable, Origin, TableError, canonical_order};
use headstart_envs::minigrid::ActionOrder;
use headstart_learner::bc::{DemoBuffer, FinishedEpisode};
use headstart_learner::{BcBatch, LearnerError};
use headstart_proto::dataset::DatasetReader;
use headstart_proto::v1::{Episode, EpisodeSource};

use crate::cmd::bad_input;

/// The serial run's demos table: the buffer server's table type, with the server's default
/// settings (seeded by the run seed, as `headstart train` seeds its server's table).
pub(super) struct SerialDemos {
    table: DemoTable,
    obs_len: usize,
    /// What every online episode's message carries (env id, level RNG, action order, obs).
    online: Episode,
}

impl DemoBuffer for SerialDemos {
    fn num_rows(&self) -> usize {
        self.table.rows()
    }

    fn obs_len(&self) -> usize {
        self.obs_len
    }

    fn sample_seeded(&mut self, batch_size: usize, seed: u64) -> Result<BcBatch, LearnerError> {
        let (obs, actions) = self.table.sample(batch_size, seed).map_err(|e| match e {
            TableError::Empty => LearnerError::Demos("the demos table is empty".into()),
            other => LearnerError::Demos(other.to_string()),
        })?;
        Ok(BcBatch { obs, actions })
    }

    /// What the server does when the learner takes version `version`'s batch: the
    /// version's episodes as actors submit them, in canonical order, as one insertion.
    fn add_online(
        &mut self,
        version: u64,
        episodes: Vec<FinishedEpisode>,
    ) -> Result<(), LearnerError> {
        let mut messages: Vec<Episode> = episodes
            .into_iter()
            .map(|e| Episode {
                level_seed: e.level_seed,
                observations: e.observations.into(),
                actions: e.actions.into(),
                rewards: e.rewards,
                terminated: e.terminated,
                truncated: e.truncated,
                policy_version: version,
                ..self.online.clone()
            })
            .collect();
        canonical_order(&mut messages);
        self.table.insert(messages, Origin::Online);
        Ok(())
    }
}

/// Loads a demo dataset into a demos table as one `SubmitDemos` call fills the server's,
/// checking it was recorded on `env_id` (and, for MiniGrid, with this action order).
pub(super) fn load_demos(
    path: &Path,
    env_id: &str,
    action_order: Option<ActionOrder>,
    seed: u64,
) -> anyhow::Result<SerialDemos> {
    let mut reader = DatasetReader::open(path).map_err(|e| bad_input(format!("--demos: {e}")))?;
    let meta = reader.metadata().clone();
    if meta.env_id != env_id {
        return Err(bad_input(format!(
            "--demos {}: recorded on {}, training on {env_id}",
            path.display(),
            meta.env_id
        )));
    }
    if let Some(order) = action_order
        && meta.action_order != order.to_string()
    {
        return Err(bad_input(format!(
            "--demos {}: actions are in `{}` order, training uses `{order}` (pass --action-order {})",
            path.display(),
            meta.action_order,
            meta.action_order
        )));
    }
    if reader.num_steps() == 0 {
        return Err(bad_input(format!(
            "--demos {}: the dataset has no rows",
            path.display()
        )));
    }
    let header = episode_header(&meta);
    let mut demos = Vec::new();
    for episode in reader.episodes() {
        let episode = episode.map_err(|e| bad_input(format!("--demos {}: {e}", path.display())))?;
        if episode.is_empty() {
            return Err(bad_input(format!(
                "--demos {}: episode {} has no steps",
                path.display(),
                episode.index
            )));
        }
        demos.push(demo_message(&header, episode));
    }
    let mut table = DemoTable::new(DemosConfig {
        seed,
        ..DemosConfig::default()
    });
    table
        .check(&demos, Origin::Offline)
        .map_err(|e| bad_input(format!("--demos {}: {e}", path.display())))?;
    table.insert(demos, Origin::Offline);
    tracing::info!(rows = table.rows(), "loaded demonstrations");
    let online = Episode {
        source: EpisodeSource::Online as i32,
        ..header
    };
    Ok(SerialDemos {
        table,
        obs_len: meta.obs_len(),
        online,
    })
}

pub(super) fn demo_buffer(demos: &mut Option<SerialDemos>) -> Option<&mut dyn DemoBuffer> {
    demos.as_mut().map(|t| t as &mut dyn DemoBuffer)
}
