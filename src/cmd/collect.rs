//! `headstart collect CONFIG [section.key=value ...] --out-dir data/paper`: the paper's
//! data-collection stage. It is `headstart train` (the same service, the same run dir) with
//! table exports: the first time the training return (`return_mean100`, a full window of
//! 100 finished episodes) exceeds each threshold, the demos table is written out as a
//! dataset, as the paper's collection runs stored their ranking buffers (docs/METHOD.md 1.6,
//! "Data-collection checkpoints": ObstructedMaze 0.1/0.6/0.9, MultiRoom 0.06/0.4/0.6, the
//! 10/60/90% buffers). The run stops once the last threshold is exported, or at
//! `learner.total_frames`, and says which thresholds it never reached.
//!
//! The export is made by the learner, between reading the update's row and publishing the
//! next version: in sync mode the table then holds exactly what that update's BC sampled
//! (the next commit waits for the next NextRollout), so a collection is a function of the
//! config and seed like the run itself. The paper checks its threshold every 10 updates;
//! this checks every update.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use headstart_buffer_server::demos::dataset::dataset_metadata;
use headstart_envs::minigrid::Task;
use headstart_learner::service::{Collected, Collection, HookError, HookFuture, UpdateRow};
use headstart_proto::client::Client;
use headstart_proto::dataset::{DatasetSource, DatasetWriter, EpisodeRef};
use headstart_proto::v1::ExportDemosRequest;
use serde_json::{Value, json};

use super::bad_input;
use super::train::TransportArg;

#[derive(Args, Debug)]
pub struct CollectArgs {
    /// A RAPID run config (`configs/rapid-*.toml`) and `section.key=value` overrides.
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Where the datasets go, named `<Task>_<quality>.safetensors` (`O1Dlhb_10`, ...), so
    /// the paper-experiment configs find them.
    #[arg(long, default_value = "data/paper")]
    pub out_dir: PathBuf,
    /// Training returns to export at, ascending (default: the paper's for the task family,
    /// named 10/60/90; other thresholds name their files by the threshold, `O1Dlhb_ret0.3`).
    #[arg(long, value_delimiter = ',')]
    pub thresholds: Vec<f64>,
    /// Run folder (default `runs/<config name>`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// The buffer server's address (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:0")]
    pub listen: String,
    /// The actors' uplink for episodes and rollout chunks.
    #[arg(long, value_enum, default_value = "shm")]
    pub transport: TransportArg,
}

/// One export the run is to make.
#[derive(Debug, Clone, PartialEq)]
pub struct Threshold {
    /// Export once `return_mean100` exceeds this.
    pub value: f64,
    pub file: PathBuf,
}

/// The paper's thresholds for a MiniGrid task family, with the quality they name
/// (docs/METHOD.md 1.6).
pub fn paper_thresholds(task: &Task) -> Option<[(f64, u32); 3]> {
    let id = task.info.gym_id;
    if id.contains("ObstructedMaze") {
        Some([(0.1, 10), (0.6, 60), (0.9, 90)])
    } else if id.contains("MultiRoom") {
        Some([(0.06, 10), (0.4, 60), (0.6, 90)])
    } else {
        None
    }
}

/// The exports for `task_id`: `asked` thresholds (named by value) or the paper's.
pub fn plan_thresholds(
    task_id: &str,
    asked: &[f64],
    out_dir: &Path,
) -> anyhow::Result<Vec<Threshold>> {
    let task = Task::from_id(task_id).map_err(|e| {
        bad_input(format!(
            "env.task {task_id:?}: collection exports MiniGrid tables ({e})"
        ))
    })?;
    let alias = task.info.alias.unwrap_or(task.info.gym_id);
    let named: Vec<(f64, String)> = if asked.is_empty() {
        let paper = paper_thresholds(&task).ok_or_else(|| {
            bad_input(format!(
                "{alias}: the paper names no thresholds for this task; give --thresholds"
            ))
        })?;
        paper
            .iter()
            .map(|&(value, quality)| (value, format!("{alias}_{quality}")))
            .collect()
    } else {
        asked
            .iter()
            .map(|&value| (value, format!("{alias}_ret{value}")))
            .collect()
    };
    if named.iter().any(|(v, _)| !v.is_finite()) || named.windows(2).any(|w| w[0].0 >= w[1].0) {
        return Err(bad_input(format!(
            "--thresholds {asked:?}: finite and strictly ascending"
        )));
    }
    Ok(named
        .into_iter()
        .map(|(value, stem)| Threshold {
            value,
            file: out_dir.join(format!("{stem}.safetensors")),
        })
        .collect())
}

/// The learner's side of a collection: which thresholds are still to export.
#[derive(Debug)]
pub struct Collector {
    thresholds: Vec<Threshold>,
    /// Index of the first threshold not yet exported.
    next: usize,
    /// What every dataset's provenance carries (the command, the config, the seed).
    provenance: Value,
}

impl Collector {
    /// From the learner's `--collect-*` flags; None when it collects nothing.
    pub fn from_flags(
        thresholds: &[f64],
        files: &[PathBuf],
        provenance: Option<&str>,
    ) -> anyhow::Result<Option<Self>> {
        if thresholds.is_empty() && files.is_empty() {
            return Ok(None);
        }
        if thresholds.len() != files.len() {
            return Err(bad_input(format!(
                "--collect-thresholds ({}) and --collect-files ({}) must pair up",
                thresholds.len(),
                files.len()
            )));
        }
        let provenance = match provenance {
            Some(text) => serde_json::from_str(text)
                .map_err(|e| bad_input(format!("--collect-provenance: {e}")))?,
            None => json!({}),
        };
        Ok(Some(Self {
            thresholds: thresholds
                .iter()
                .zip(files)
                .map(|(&value, file)| Threshold {
                    value,
                    file: file.clone(),
                })
                .collect(),
            next: 0,
            provenance,
        }))
    }

    /// A resumed learner: thresholds that a kept metrics row already exceeded were
    /// exported (the export precedes the row), so they are not made again.
    pub fn skip_reached(&mut self, metrics: &Path) -> anyhow::Result<()> {
        let Ok(text) = std::fs::read_to_string(metrics) else {
            return Ok(());
        };
        let best = text
            .lines()
            .filter_map(|line| serde_json::from_str::<Value>(line).ok())
            .filter_map(|row| row["return_mean100"].as_f64())
            .fold(f64::NEG_INFINITY, f64::max);
        while self.next < self.thresholds.len() && best > self.thresholds[self.next].value {
            self.next += 1;
        }
        Ok(())
    }

    /// The thresholds a full-window training return of `ret` newly exceeds.
    pub fn due(&self, ret: Option<f64>) -> &[Threshold] {
        let Some(ret) = ret else {
            return &[];
        };
        let reached = self.thresholds[self.next..]
            .iter()
            .take_while(|t| ret > t.value)
            .count();
        &self.thresholds[self.next..self.next + reached]
    }

    pub fn remaining(&self) -> usize {
        self.thresholds.len() - self.next
    }

    /// Exports the server's table as each due threshold's dataset (the same table for
    /// thresholds one update passes together); returns one `collected` event each.
    pub async fn export_due(
        &mut self,
        client: &mut Client,
        row: &UpdateRow,
    ) -> anyhow::Result<Vec<Collected>> {
        let due = self.due(row.return_mean100).to_vec();
        if due.is_empty() {
            return Ok(Vec::new());
        }
        let mut stream = client
            .export_demos(ExportDemosRequest {
                max_episodes: 0,
                // A dataset holds whole episodes (every one replays to its end): the
                // episode the table keeps only in part is left out, and counted.
                complete_only: true,
            })
            .await
            .context("ExportDemos")?
            .into_inner();
        let mut episodes = Vec::new();
        while let Some(episode) = stream.message().await.context("ExportDemos")? {
            episodes.push(episode);
        }
        let mut events = Vec::new();
        for threshold in due {
            let mut provenance = self.provenance.clone();
            provenance["threshold"] = threshold.value.into();
            provenance["update"] = row.update.into();
            provenance["frames"] = row.frames.into();
            provenance["return_mean100"] = row.return_mean100.into();
            provenance["episodes_total"] = row.episodes_total.into();
            let exported: usize = episodes.iter().map(|e| e.actions.len()).sum();
            let table_rows = row.demo_rows;
            provenance["table_rows"] = table_rows.into();
            provenance["partial_rows_left_out"] = table_rows.saturating_sub(exported as u64).into();
            let written = write_dataset(&threshold.file, &episodes, &provenance)?;
            self.next += 1;
            events.push(Collected {
                threshold: threshold.value,
                file: threshold.file.display().to_string(),
                episodes: written.num_episodes,
                rows: written.num_steps,
                update: row.update,
                frames: row.frames,
                return_mean100: row.return_mean100,
                remaining: self.remaining(),
            });
        }
        Ok(events)
    }
}

/// The learner service's side of a collection.
impl Collection for Collector {
    fn resumed(&mut self, metrics: &Path) -> Result<(), HookError> {
        Ok(self.skip_reached(metrics)?)
    }

    fn after_update<'a>(
        &'a mut self,
        client: &'a mut Client,
        row: &'a UpdateRow,
    ) -> HookFuture<'a, Vec<Collected>> {
        Box::pin(async move { Ok(self.export_due(client, row).await?) })
    }
}

/// The exported table as a dataset file (replaced atomically), `provenance` as its
/// `source_detail`.
fn write_dataset(
    path: &Path,
    episodes: &[headstart_proto::v1::Episode],
    provenance: &Value,
) -> anyhow::Result<headstart_proto::dataset::WrittenDataset> {
    let first = episodes
        .first()
        .context("the demos table is empty: nothing to export")?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let metadata = dataset_metadata(first, DatasetSource::Online, provenance.to_string())
        .map_err(|e| anyhow::anyhow!("exporting the demos table: {e}"))?;
    let mut writer = DatasetWriter::create(path, metadata)
        .with_context(|| format!("creating {}", path.display()))?;
    for episode in episodes {
        writer
            .write_episode(EpisodeRef {
                level_seed: episode.level_seed,
                obs: &episode.observations,
                actions: &episode.actions,
                rewards: &episode.rewards,
            })
            .with_context(|| format!("writing {}", path.display()))?;
    }
    writer
        .finish()
        .with_context(|| format!("writing {}", path.display()))
}

/// The commit this binary was built from (`git describe` at build time), or "unknown".
pub fn build_commit() -> &'static str {
    option_env!("HEADSTART_COMMIT").unwrap_or("unknown")
}

pub fn run(args: CollectArgs) -> anyhow::Result<()> {
    super::train_service::collect(args)
}
