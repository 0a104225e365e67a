//! `headstart demos`: demonstration datasets (docs/datasets.md). Generate them with the
//! expert bot or a random policy (Procgen: random policy, e.g. the paper's
//! Buffer_1ep_random), import the paper's `.npy` buffers or Minari datasets, replay-verify
//! them, print the paper's buffer table, and export back to the paper's layout or to Minari.

mod card;
pub mod client;
mod export;
mod generate;
mod generate_procgen;
mod import;
mod levels;
mod minari;
mod stats;
#[cfg(test)]
mod tests;
mod verify;

pub use generate_procgen::RandomPlay;

use std::path::Path;

use clap::Subcommand;
use headstart_proto::dataset::{DatasetError, DatasetReader};

use super::BadInput;

#[derive(Subcommand)]
pub enum DemosCommand {
    /// Record episodes with the expert bot (or a random policy) into a dataset file.
    Generate(generate::GenerateArgs),
    /// Convert one of the paper's ranking-buffer `.npy` files into a dataset.
    ImportNpy(import::ImportArgs),
    /// Convert a MiniGrid dataset in Minari's format (a directory or a dataset id) into a dataset.
    ImportMinari(minari::import::ImportMinariArgs),
    /// Regenerate every episode's level, replay its actions, compare observations and rewards.
    Verify(verify::VerifyArgs),
    /// The paper's buffer table: levels, trajectories per level, mean length and return.
    Stats(stats::StatsArgs),
    /// Write a dataset in the paper's ranking-buffer `.npy` layout, or as a Minari dataset.
    Export(export::ExportArgs),
    /// Stream a dataset into a live buffer server (SubmitDemos).
    Submit(client::SubmitArgs),
}

pub fn run(command: DemosCommand) -> anyhow::Result<()> {
    match command {
        DemosCommand::Generate(args) => generate::run(&args),
        DemosCommand::ImportNpy(args) => import::run(&args),
        DemosCommand::ImportMinari(args) => minari::import::run(&args),
        DemosCommand::Verify(args) => verify::run(&args),
        DemosCommand::Stats(args) => stats::run(&args),
        DemosCommand::Export(args) => export::run(&args),
        DemosCommand::Submit(args) => client::submit(&args),
    }
}

/// Opens a dataset; a missing, corrupt or inconsistent file is the user's input (exit 2).
fn open_dataset(path: &Path) -> anyhow::Result<DatasetReader> {
    DatasetReader::open(path).map_err(dataset_error)
}

/// Dataset errors about the file's contents are bad input; I/O failures while writing are not.
fn dataset_error(error: DatasetError) -> anyhow::Error {
    match error {
        DatasetError::Io { ref source, .. } if source.kind() != std::io::ErrorKind::NotFound => {
            anyhow::Error::new(error)
        }
        other => anyhow::Error::new(BadInput(other.to_string())),
    }
}
