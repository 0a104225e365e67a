//! `demos export`: a MiniGrid dataset in the paper's ranking-buffer `.npy` layout
//! (docs/METHOD.md 4), actions renumbered to the paper's order, for the paper's own code;
//! or, with `--format minari`, as a Minari dataset (`minari::export`).

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use headstart_envs::minigrid::ActionOrder;
use headstart_proto::dataset::paper_buffer::export_paper_buffer;
use serde_json::json;

use super::levels::replay_settings;
use super::{dataset_error, minari, open_dataset};

#[derive(Args)]
pub struct ExportArgs {
    /// Dataset to export.
    pub file: PathBuf,
    /// `npy`: the paper's ranking buffer (float64 rows of 307 columns); `minari`: a Minari
    /// dataset directory `<root>/<namespace>/<name>-v<N>` (needs Python's minari package).
    #[arg(long, value_enum, default_value = "npy")]
    pub format: ExportFormat,
    /// Output: the `.npy` file, or the Minari dataset directory (must not exist).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExportFormat {
    Npy,
    Minari,
}

pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let mut reader = open_dataset(&args.file)?;
    if args.format == ExportFormat::Minari {
        return minari::export::run(reader, &args.file, &args.out);
    }
    let (_, _, order) = replay_settings(&args.file.display().to_string(), reader.metadata())?;
    let mut to_paper = [0u8; 7];
    for (index, slot) in to_paper.iter_mut().enumerate() {
        let action = order.decode(index as u8).expect("index below 7");
        *slot = ActionOrder::Paper.encode(action);
    }
    let rows = export_paper_buffer(&mut reader, &to_paper, &args.out).map_err(dataset_error)?;
    println!(
        "{}",
        json!({ "file": args.file.display().to_string(), "out": args.out.display().to_string(), "rows": rows })
    );
    Ok(())
}
