//! `headstart`: one binary carrying every role and tool (see docs/ARCHITECTURE.md, "Layout").
//!
//! Each subcommand lives in its own module under `cmd/`. Errors are `anyhow` here at the
//! binary edge; an error whose chain holds a [`cmd::BadInput`] (unknown task, bad seed,
//! action out of range, ...) exits with code 2, like clap's own usage errors, and
//! everything else exits with code 1.

mod cmd;
mod config;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "headstart",
    version,
    about = "RL in procedurally generated environments, sped up by offline demonstrations"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// An actor: steps envs with the latest weights, streams rollouts and episodes (or evaluates).
    Actor(cmd::actor::ActorArgs),
    /// Benchmarks that print one JSON line each.
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
    /// The buffer server: rollout queue, RAPID-ranked demos table, weights broadcast.
    BufferServer(cmd::buffer_server::BufferServerArgs),
    /// A self-signed CA and a server certificate it signs (plus a client one), for TLS.
    Certs(cmd::certs::CertsArgs),
    /// Check run configs (`configs/*.toml`) and print them resolved, one JSON line each.
    CheckConfig(cmd::check_config::CheckConfigArgs),
    /// A TCP proxy adding a fixed one-way delay each way (test and benchmark tool: the
    /// stand-in for a long link in scripts/multihost-test.sh).
    #[command(hide = true)]
    DelayProxy(cmd::delay_proxy::DelayProxyArgs),
    /// Demonstration datasets: generate, import-npy, import-minari, verify, stats, export, submit.
    #[command(subcommand)]
    Demos(cmd::demos::DemosCommand),
    /// Run environments directly: replay actions on a level, benchmark stepping.
    #[command(subcommand)]
    Env(cmd::env::EnvCommand),
    /// The paper's data collection: a RAPID run that exports its demos table as a dataset
    /// the first time the training return passes each threshold (10/60/90% buffers).
    Collect(cmd::collect::CollectArgs),
    /// Play a trained policy (run folder, checkpoint or weights) on a level range: return,
    /// success rate, episode length, per-level results (`--json`: one JSON object).
    Eval(cmd::eval::EvalArgs),
    /// The learner role: NextRollout, PPO, BC from the demos table, publish v+1.
    Learner(cmd::learner::LearnerArgs),
    /// Lease an actor id from the buffer server and print it (actors without an ordinal,
    /// e.g. a Kubernetes Deployment's pods).
    LeaseId(cmd::lease_id::LeaseIdArgs),
    /// What one role of a run takes (`--role`): the buffer server's config file or a
    /// role's command line, as `train` plans it (the container entrypoint starts roles so).
    Plan(cmd::plan::PlanArgs),
    /// Draw `curve.png` (return against frames) from run folders' metrics.jsonl.
    Plot(cmd::plot::PlotArgs),
    /// A live run at a glance from the buffer server's Stats (`--json`: one JSON line).
    Status(cmd::status::StatusArgs),
    /// Run every config x seed as `train` runs, N at a time, resumable (`--dry-run`: list).
    Sweep(cmd::sweep::SweepArgs),
    /// Train a policy: buffer server + learner + actors from a run config (`--serial`: one process).
    Train(cmd::train::TrainArgs),
}

fn main() -> ExitCode {
    init_tracing();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Actor(args) => cmd::actor::run(args),
        Command::Bench(command) => cmd::bench::run(command),
        Command::BufferServer(args) => cmd::buffer_server::run(args),
        Command::Certs(args) => cmd::certs::run(args),
        Command::CheckConfig(args) => cmd::check_config::run(args),
        Command::DelayProxy(args) => cmd::delay_proxy::run(args),
        Command::Demos(command) => cmd::demos::run(command),
        Command::Learner(args) => cmd::learner::run(args),
        Command::LeaseId(args) => cmd::lease_id::run(args),
        Command::Env(command) => cmd::env::run(command),
        Command::Collect(args) => cmd::collect::run(args),
        Command::Eval(args) => cmd::eval::run(args),
        Command::Plan(args) => cmd::plan::run(args),
        Command::Plot(args) => cmd::plot::run(args),
        Command::Status(args) => cmd::status::run(args),
        Command::Sweep(args) => cmd::sweep::run(args),
        Command::Train(args) => cmd::train::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            if error.chain().any(|cause| cause.is::<cmd::BadInput>()) {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Logs go to stderr (stdout carries JSON output), filtered by `RUST_LOG` (default `warn`).
fn init_tracing() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
