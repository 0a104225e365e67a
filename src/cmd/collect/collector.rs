//! The learner's side of a collection: which thresholds are still to export, and the demos
//! table written out as a dataset when the training return passes one.

use std::path::{Path, PathBuf};

use anyhow::Context;
use headstart_buffer_server::demos::dataset::dataset_metadata;
use headstart_learner::service::{Collected, Collection, HookError, HookFuture, UpdateRow};
use headstart_proto::client::Client;
use headstart_proto::dataset::{DatasetSource, DatasetWriter, EpisodeRef};
use headstart_proto::v1::ExportDemosRequest;
use serde_json::{Value, json};

use super::Threshold;
use crate::cmd::bad_input;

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
            .write_episode(EpisodeRef::from(episode))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    writer
        .finish()
        .with_context(|| format!("writing {}", path.display()))
}
