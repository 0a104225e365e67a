//! `headstart plan CONFIG [section.key=value ...] --role ROLE`: what one role of a run takes,
//! planned exactly as `headstart train` plans it (`train_service::plan`). For the buffer
//! server it prints its config file (TOML); for every other role its command line, one
//! argument per line (readable with bash's `mapfile -t`), without the leading `headstart`.
//!
//! The container entrypoint (`deploy/entrypoint.sh`) starts every role from these lines, so
//! a compose or Swarm service runs each key of its config as `headstart train` would. The
//! clients' TLS flags (`--tls-ca`, ..., or their `HEADSTART_TLS_*` variables) are carried
//! onto every client role's line. Two flags `headstart train` adds on one host are not
//! planned: the actors' `--state-dir` (a folder of the run dir) and the learner's
//! `--require-full-batches` (a scaled-down service must not stall the learner).

use std::io::Write;

use clap::{Args, ValueEnum};

use super::bad_input;
use super::train_service::{plan, resolve};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PlanRole {
    /// The buffer server's `--config` file (TOML).
    ServerConfig,
    /// `learner ...`
    Learner,
    /// `actor ...` of rollout actor `--actor-id`.
    Actor,
    /// `actor --evaluator ...` as actor `--actor-id` (default: actors.count).
    Evaluator,
    /// `demos submit DATASET ...` of the config's `demos.dataset`.
    Submit,
}

#[derive(Args, Debug)]
pub struct PlanArgs {
    /// A run config file and `section.key=value` overrides, as `headstart train` takes them
    /// (no file: the default job).
    pub inputs: Vec<String>,
    #[arg(long, value_enum)]
    pub role: PlanRole,
    /// The buffer server's address the roles connect to.
    #[arg(long, default_value = "grpc://127.0.0.1:50051")]
    pub server: String,
    /// Actor id: rollout actors 0 .. actors.count; its env slots start at id x actors.envs.
    #[arg(long)]
    pub actor_id: Option<usize>,
    /// Rollout actors send over the buffer server's shared-memory uplink of this name.
    #[arg(long, value_name = "NAME")]
    pub shm: Option<String>,
    /// TLS flags (or `HEADSTART_TLS_CA`, ... variables) every client role's line carries.
    #[command(flatten)]
    pub tls: super::TlsArgs,
}

pub fn run(args: PlanArgs) -> anyhow::Result<()> {
    let (config, _) = resolve::load(&args.inputs)?;
    let grpc = args.server.as_str();
    headstart_proto::client::endpoint_uri(grpc).map_err(|e| bad_input(e.to_string()))?;
    let mut line = match args.role {
        PlanRole::ServerConfig => {
            print!("{}", plan::server_toml(&config));
            return Ok(());
        }
        PlanRole::Learner => plan::learner_args(&config, grpc),
        PlanRole::Actor => plan::actor_args(
            &config,
            grpc,
            args.actor_id.unwrap_or(0),
            args.shm.as_deref(),
        ),
        PlanRole::Evaluator => {
            let id = args.actor_id.unwrap_or(config.actors.count);
            plan::evaluator_args(&config, grpc, id).ok_or_else(|| {
                bad_input("--role evaluator: set env.test_levels and actors.eval_episodes > 0")
            })?
        }
        PlanRole::Submit => plan::submit_args(&config, grpc)
            .ok_or_else(|| bad_input("--role submit: the config has no demos.dataset"))?,
    };
    // Checked here, so a bad file fails the plan rather than the role it is planned for.
    args.tls.resolve()?;
    line.extend(args.tls.to_args());
    let mut out = std::io::stdout().lock();
    for arg in line {
        if arg.contains('\n') {
            return Err(bad_input(format!("{arg:?}: an argument with a line break")));
        }
        writeln!(out, "{arg}")?;
    }
    Ok(())
}
