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

mod collector;

use std::path::{Path, PathBuf};

use clap::Args;
use headstart_envs::minigrid::Task;

use super::bad_input;
use super::train::TransportArg;

pub use collector::Collector;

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
    /// TLS between the roles, as `headstart train` takes it (`--tls auto`, or the buffer
    /// server's --tls-cert/--tls-key and the clients' --tls-ca...).
    #[command(flatten)]
    pub tls: super::train_service::tls::ServiceTlsArgs,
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

/// The commit this binary was built from (`git describe` at build time), or "unknown".
pub fn build_commit() -> &'static str {
    option_env!("HEADSTART_COMMIT").unwrap_or("unknown")
}

pub fn run(args: CollectArgs) -> anyhow::Result<()> {
    super::train_service::collect(args)
}
