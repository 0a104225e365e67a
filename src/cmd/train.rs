//! `headstart train --serial`: a vector env and the learner in one process (no network), for
//! debugging and tests. Writes what the learner role writes, in the same layout:
//! `<run-dir>/metrics.jsonl` (one row per PPO update, the role's schema) and
//! `<run-dir>/checkpoints/latest.safetensors` (every `--checkpoint-every` updates and at the
//! end); `--resume` continues a run from its checkpoint, bit-identically.
//!
//! With `--demos`, BC samples the buffer server's own RAPID demos table (one in this
//! process), filled as `headstart demos submit` fills the server and fed every update's
//! finished episodes in the server's canonical order, so a sync service run with the same
//! seed and envs gives the same weights (README, "Determinism"). The checkpoint does not
//! carry the table: `--resume` refills it from the dataset and the replayed episodes.

mod serial;
mod serial_demos;

use std::path::PathBuf;

use clap::Args;
use headstart_learner::Backend;

use super::bad_input;

/// How a service-mode run's actors send episodes and rollout chunks to the buffer server.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TransportArg {
    /// The server's shared-memory uplink (`buffer-server --shm`, a name unique to the run);
    /// heartbeats acknowledge it, weights and control stay on gRPC.
    Shm,
    /// SubmitEpisodes / SubmitRollouts calls.
    Grpc,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Without --serial: a run config (`configs/*.toml`; default: O1Dlhb from the bundled bot
    /// demos) and `section.key=value` overrides, run as buffer server + learner + actors.
    pub inputs: Vec<String>,
    /// Service mode: stop once the training return (mean of the last 100 finished
    /// episodes; only a full window counts) reaches this (default job: 0.8).
    #[arg(long)]
    pub target_return: Option<f64>,
    /// Service mode: stop once the evaluator's test return (a whole evaluation of
    /// `actors.eval_episodes` episodes on `env.test_levels`) reaches this.
    #[arg(long)]
    pub target_test_return: Option<f64>,
    /// Service mode: the buffer server's address (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:0")]
    pub listen: String,
    /// Service mode: TLS between the roles (`--tls auto`, or the buffer server's
    /// --tls-cert/--tls-key and the clients' --tls-ca...).
    #[command(flatten)]
    pub tls: super::train_service::tls::ServiceTlsArgs,
    /// Service mode: a chaos run. SIGKILL a role (an actor, the evaluator, the learner or
    /// the buffer server), picked with the moment by a generator seeded with SEED, again
    /// and again until the run ends; every role is restarted as after any fault (no limit
    /// on restarts). Prints a `chaos_kill` line per kill. A sync run ends with the weights
    /// of the same run without `--chaos` (`scripts/chaos.sh` checks it).
    #[arg(long, value_name = "SEED")]
    pub chaos: Option<u64>,
    /// With --chaos: the pause before each kill is drawn uniformly from MIN..MAX
    /// milliseconds.
    #[arg(long, value_name = "MIN..MAX", default_value = "1000..4000")]
    pub chaos_pause_ms: String,
    /// Service mode: the actors' uplink for episodes and rollout chunks (every role runs
    /// on this host, so shared memory by default).
    #[arg(long, value_enum, default_value = "shm")]
    pub transport: TransportArg,
    /// Run the env and the learner in this process (no network).
    #[arg(long)]
    pub serial: bool,
    /// MiniGrid task id (`MiniGrid-DoorKey-5x5-v0`, `DoorKey-5x5`, or an alias like `O1Dlhb`)
    /// or `procgen:<game>` (shared IMPALA network; CPU training of it is slow). --serial only.
    #[arg(long)]
    pub task: Option<String>,
    /// Demonstration dataset (safetensors, `headstart demos ...`) for BC.
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// BC steps before online RL (paper 3,000 or 10,000); needs --demos.
    #[arg(long, default_value_t = 0)]
    pub pretrain_steps: usize,
    /// BC steps after every PPO update (paper 5); used when --demos is given.
    #[arg(long, default_value_t = 5)]
    pub bc_batches: usize,
    /// Rows per BC step.
    #[arg(long, default_value_t = 256)]
    pub bc_batch_size: usize,
    /// Adam learning rate (PPO and BC); default Table A: MiniGrid 1e-4, Procgen 5e-4.
    #[arg(long)]
    pub lr: Option<f64>,
    /// --serial: which code runs the PPO and BC steps (auto, candle, fused; service mode:
    /// learner.backend).
    #[arg(long, default_value = "auto", value_name = "auto|candle|fused")]
    pub backend: Backend,
    /// Envs stepped in lock-step.
    #[arg(long, default_value_t = 16)]
    pub envs: usize,
    /// Frames per PPO update over all envs (a multiple of --envs).
    #[arg(long, default_value_t = 2048)]
    pub steps_per_update: usize,
    /// Seeds parameter init, action sampling, minibatch shuffles, BC sampling and levels.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Stop after this many frames (`--max-steps` is the episode limit everywhere else).
    #[arg(long, default_value_t = 10_000_000)]
    pub max_frames: u64,
    /// Output folder (default `runs/serial-<task>-s<seed>`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Training levels: seeds 0..N (paper: MiniGrid 10,000; Procgen 200, 0 = unlimited).
    #[arg(long, default_value_t = 10_000)]
    pub num_train_levels: u64,
    /// Level RNG backend: numpy (minigrid 3.x) or gym021 (the paper's levels).
    #[arg(long, default_value = "numpy")]
    pub rng: String,
    /// Action order: upstream (Farama) or paper.
    #[arg(long, default_value = "upstream")]
    pub action_order: String,
    /// Bootstrap from V(final obs) on time-outs (the paper treats them as terminal).
    #[arg(long)]
    pub bootstrap_on_timeout: bool,
    /// Write a checkpoint every N updates (0: only at the end).
    #[arg(long, default_value_t = 50)]
    pub checkpoint_every: u64,
    /// Continue the run in --run-dir from its checkpoint (same config or arguments as the
    /// original). Service mode: the buffer server restores its table from the run's
    /// `buffer-data`, the learner resumes from `checkpoints/latest.safetensors`, MiniGrid
    /// actors take their slots up from `actor-state` (Procgen actors start their slots
    /// anew: libenv's level state cannot be saved).
    #[arg(long)]
    pub resume: bool,
    /// --serial: episodes of the BC-only evaluation after pre-training (default 100; 0:
    /// none), on the training levels and --test-levels, written to metrics.jsonl as the
    /// `pretrain_eval` row (service mode: learner.pretrain_eval_episodes).
    #[arg(long)]
    pub pretrain_eval_episodes: Option<usize>,
    /// --serial: held-out test levels `A..B` the BC-only evaluation also plays (service
    /// mode: env.test_levels).
    #[arg(long)]
    pub test_levels: Option<String>,
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    if args.serial && args.chaos.is_some() {
        return Err(bad_input(
            "--chaos kills the roles of a service run: it does not go with --serial",
        ));
    }
    if !args.serial {
        if args.pretrain_eval_episodes.is_some() || args.test_levels.is_some() {
            return Err(bad_input(
                "--pretrain-eval-episodes and --test-levels belong to --serial; without it, \
                 set learner.pretrain_eval_episodes and env.test_levels",
            ));
        }
        return super::train_service::run(args);
    }
    serial::run(args)
}
