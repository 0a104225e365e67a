//! `headstart train [CONFIG.toml] [section.key=value ...]` (no `--serial`): a whole
//! distributed run on this machine. Spawns this executable as the buffer server (its
//! `ready` line gives the address), submits the config's demos, then the learner and
//! `actors.count` actors (global first slots, so the split is deterministic), and stops
//! them all at `learner.total_frames`, at `--target-return`, or on Ctrl-C / SIGTERM.
//!
//! Leaves in `runs/<name>/` (or `--run-dir`): `config.toml` (resolved; a first comment names
//! the transport), `buffer-server.toml`, `metrics.jsonl` (written by the learner itself: its
//! rows plus `actors_alive`, `demos_rows`, `policy_lag_*`, `test_return`, `wall_s`),
//! `checkpoints/latest.safetensors`, `curve.png` (return_mean100 against frames),
//! `summary.json` and `logs/<role>.log`. Stdout carries JSON lines (`spawned` with pids,
//! `update`, `restarted`, `stopped`); stderr one progress line per update.
//!
//! Determinism (sync mode): bit-identical weights after every update run to run, across
//! actor splits of the same global slots, and against `--serial` with the same slots, BC
//! pre-training and concurrent BC included (`tests/determinism.rs`, `tests/train.rs`; the
//! README's "Determinism" section says why and what is not covered). A restarted actor, or
//! a `NextRollout` that timed out, breaks it: the new process replays its slots from the
//! seed, not from where it died.

mod children;
mod plan;
mod resolve;
mod supervise;

use anyhow::Context;
use serde_json::json;

use super::train::TrainArgs;

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    if args.task.is_some() || args.demos.is_some() || args.resume {
        return Err(super::bad_input(
            "--task, --demos and --resume belong to --serial; without it, give a config \
             and overrides such as env.task=DoorKey-5x5",
        ));
    }
    let resolved = resolve::resolve(&args.inputs, args.target_return)?;
    let listen = args.listen.strip_prefix("grpc://").unwrap_or(&args.listen);
    listen
        .parse::<std::net::SocketAddr>()
        .map_err(|_| super::bad_input(format!("--listen {listen:?}: expected HOST:PORT")))?;
    let run_dir = resolve::run_dir(&resolved.config, args.run_dir.as_deref());
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("creating run dir {}", run_dir.display()))?;
    // A new run starts from an empty table, not from a previous run's snapshot in this folder.
    let data_dir = run_dir.join("buffer-data");
    if data_dir.exists() {
        std::fs::remove_dir_all(&data_dir)
            .with_context(|| format!("clearing {}", data_dir.display()))?;
    }
    let shm = resolve::uplink_name(args.transport, &run_dir);
    let resolved_path = run_dir.join("config.toml");
    std::fs::write(
        &resolved_path,
        resolve::resolved_toml(&resolved.config, shm.as_deref())?,
    )
    .with_context(|| format!("writing {}", resolved_path.display()))?;
    let title = resolved.config.name.clone();
    let launch = supervise::Launch {
        config: resolved.config,
        target_return: resolved.target_return,
        run_dir: run_dir.clone(),
        listen: listen.to_owned(),
        exe: std::env::current_exe().context("locating this executable")?,
        shm,
    };
    // One thread: the children's PR_SET_PDEATHSIG follows the thread that spawned them.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let outcome = runtime.block_on(supervise::run(launch))?;
    let curve = run_dir.join("curve.png");
    super::plot::write_curve(&outcome.curve, &title, &curve)?;
    let summary = json!({
        "event": "stopped",
        "reason": outcome.reason,
        "run_dir": run_dir.display().to_string(),
        "updates": outcome.updates,
        "frames": outcome.frames,
        "return_mean100": outcome.return_mean100,
        "time_to_target_s": outcome.time_to_target_s,
    });
    std::fs::write(run_dir.join("summary.json"), format!("{summary}\n"))?;
    supervise::print(&summary);
    Ok(())
}
