//! The run itself: buffer server up (its `ready` line gives the address), demos submitted,
//! learner and actors started; then one metrics row per learner update (its row plus the
//! server's `actors_alive` and `demos_rows`), a dead actor restarted with the same id and
//! slots, and everything stopped at `total_frames` (the learner exits), at the target
//! return, or on SIGINT/SIGTERM.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use headstart_buffer_server::client;
use serde_json::{Value, json};
use tokio_util::sync::CancellationToken;

use super::children::{Children, Event, Role};
use super::plan;
use crate::cmd::bad_input;
use crate::config::RunConfig;

/// A dead actor is restarted at most this many times.
const MAX_RESTARTS: u32 = 5;
/// How long a role gets between SIGTERM and SIGKILL.
const GRACE: Duration = Duration::from_secs(10);

pub struct Launch {
    pub config: RunConfig,
    pub target_return: Option<f64>,
    pub run_dir: PathBuf,
    pub listen: String,
    pub exe: PathBuf,
}

/// What the run reached.
#[derive(Debug, Default)]
pub struct Outcome {
    pub reason: &'static str,
    pub updates: u64,
    pub frames: u64,
    pub return_mean100: Option<f64>,
    /// Seconds from the learner's start to the first row at or above the target.
    pub time_to_target_s: Option<f64>,
    /// (frames, return_mean100) per update.
    pub curve: Vec<(f64, f64)>,
}

pub fn print(value: &Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{value}");
    let _ = out.flush();
}

pub async fn run(launch: Launch) -> anyhow::Result<Outcome> {
    let shutdown = CancellationToken::new();
    tokio::spawn(crate::cmd::actor::cancel_on_signal(shutdown.clone()));
    let mut children = Children::new(launch.exe.clone(), launch.run_dir.join("logs"))?;
    let mut outcome = Outcome::default();
    let result = drive(&launch, &mut children, &shutdown, &mut outcome).await;
    children.stop_all(GRACE).await;
    result.map(|()| outcome)
}

/// Waits for `role`'s JSON line with `"event": event`.
async fn wait_event(
    children: &mut Children,
    role: Role,
    event: &str,
    shutdown: &CancellationToken,
) -> anyhow::Result<Option<Value>> {
    loop {
        let next = tokio::select! {
            next = children.next() => next,
            _ = shutdown.cancelled() => return Ok(None),
        };
        match next {
            Event::Line(r, line) if r == role => {
                if let Ok(value) = serde_json::from_str::<Value>(&line)
                    && value["event"] == event
                {
                    return Ok(Some(value));
                }
            }
            Event::Exited(r, status) if r == role => {
                anyhow::bail!(
                    "{} exited ({}) before `{event}`; see {}",
                    role.name(),
                    describe(&status),
                    children.log_path(role).display()
                );
            }
            _ => {}
        }
    }
}

fn describe(status: &std::io::Result<std::process::ExitStatus>) -> String {
    match status {
        Ok(status) => status.to_string(),
        Err(e) => e.to_string(),
    }
}

async fn start_server(
    launch: &Launch,
    children: &mut Children,
    shutdown: &CancellationToken,
) -> anyhow::Result<Option<String>> {
    let server_config = launch.run_dir.join("buffer-server.toml");
    std::fs::write(&server_config, plan::server_toml(&launch.config))
        .with_context(|| format!("writing {}", server_config.display()))?;
    let args = plan::server_args(
        &launch.listen,
        &launch.run_dir.join("buffer-data"),
        &server_config,
    );
    let pid = children.spawn(Role::Server, &args)?;
    let Some(ready) = wait_event(children, Role::Server, "ready", shutdown).await? else {
        return Ok(None);
    };
    let grpc = ready["grpc"]
        .as_str()
        .context("the buffer server's ready line has no address")?
        .to_owned();
    print(&json!({"event": "spawned", "role": "buffer-server", "pid": pid, "grpc": grpc}));
    Ok(Some(grpc))
}

/// Streams the config's dataset into the server; false when interrupted by a signal.
async fn submit_demos(
    launch: &Launch,
    children: &mut Children,
    grpc: &str,
    shutdown: &CancellationToken,
) -> anyhow::Result<bool> {
    let Some(demos) = &launch.config.demos else {
        return Ok(true);
    };
    children.spawn(Role::Submit, &plan::submit_args(&demos.dataset, grpc))?;
    loop {
        let event = tokio::select! {
            event = children.next() => event,
            _ = shutdown.cancelled() => return Ok(false),
        };
        if let Event::Exited(Role::Submit, status) = event {
            return match status {
                Ok(s) if s.success() => Ok(true),
                other => Err(anyhow::anyhow!(
                    "submitting {} failed ({}); see {}",
                    demos.dataset.display(),
                    describe(&other),
                    children.log_path(Role::Submit).display()
                )),
            };
        }
    }
}

fn spawn_actor(
    launch: &Launch,
    children: &mut Children,
    grpc: &str,
    index: usize,
) -> anyhow::Result<()> {
    let pid = children.spawn(
        Role::Actor(index),
        &plan::actor_args(&launch.config, grpc, index),
    )?;
    print(&json!({"event": "spawned", "role": "actor", "actor_id": index, "pid": pid}));
    Ok(())
}

async fn drive(
    launch: &Launch,
    children: &mut Children,
    shutdown: &CancellationToken,
    outcome: &mut Outcome,
) -> anyhow::Result<()> {
    outcome.reason = "signal";
    let Some(grpc) = start_server(launch, children, shutdown).await? else {
        return Ok(());
    };
    let mut client = client::connect(&grpc, None)
        .await
        .with_context(|| format!("connecting to {grpc}"))?;
    if !submit_demos(launch, children, &grpc, shutdown).await? {
        return Ok(());
    }
    let config = &launch.config;
    let started = Instant::now();
    let pid = children.spawn(Role::Learner, &plan::learner_args(config, &grpc))?;
    print(&json!({"event": "spawned", "role": "learner", "pid": pid}));
    for index in 0..config.actors.count {
        spawn_actor(launch, children, &grpc, index)?;
    }
    if let Some(args) = plan::evaluator_args(config, &grpc) {
        let pid = children.spawn(Role::Evaluator, &args)?;
        print(&json!({"event": "spawned", "role": "evaluator", "pid": pid}));
    }
    let metrics_path = launch.run_dir.join("metrics.jsonl");
    let mut metrics = std::fs::File::create(&metrics_path)
        .with_context(|| format!("creating {}", metrics_path.display()))?;
    let mut evaluations: Option<std::fs::File> = None;
    let mut restarts = vec![0u32; config.actors.count];
    loop {
        let event = tokio::select! {
            event = children.next() => event,
            _ = shutdown.cancelled() => return Ok(()),
        };
        match event {
            Event::Line(Role::Learner, line) => {
                let Ok(Value::Object(mut row)) = serde_json::from_str::<Value>(&line) else {
                    continue;
                };
                match row.get("event").and_then(Value::as_str) {
                    Some("pretrained") => eprintln!(
                        "[train] pre-trained {} BC steps, loss {:.4} ({:.0} s)",
                        row["steps"],
                        row["bc_loss"].as_f64().unwrap_or(f64::NAN),
                        started.elapsed().as_secs_f64()
                    ),
                    Some("update") => {
                        row.remove("event");
                        let stats = crate::cmd::status::fetch(&mut client).await?;
                        let wall_s = started.elapsed().as_secs_f64();
                        row.insert("actors_alive".into(), stats.actors_alive.into());
                        row.insert("demos_rows".into(), stats.demo_rows.into());
                        row.insert("server_frames".into(), stats.frames.into());
                        row.insert("wall_s".into(), wall_s.into());
                        let row = Value::Object(row);
                        writeln!(metrics, "{row}").context("writing metrics.jsonl")?;
                        metrics.flush()?;
                        if record(outcome, &row, wall_s, launch.target_return, &stats) {
                            outcome.reason = "target_return";
                            return Ok(());
                        }
                    }
                    _ => {}
                }
            }
            Event::Line(Role::Evaluator, line) => {
                if line.contains("\"evaluation\"") {
                    let file = match evaluations.as_mut() {
                        Some(f) => f,
                        None => evaluations.insert(std::fs::File::create(
                            launch.run_dir.join("evaluations.jsonl"),
                        )?),
                    };
                    writeln!(file, "{line}")?;
                }
            }
            Event::Line(..) => {}
            Event::Exited(Role::Learner, status) => {
                return match status {
                    Ok(s) if s.success() => {
                        outcome.reason = "total_frames";
                        Ok(())
                    }
                    other => Err(anyhow::anyhow!(
                        "the learner failed ({}); see {}",
                        describe(&other),
                        children.log_path(Role::Learner).display()
                    )),
                };
            }
            Event::Exited(Role::Actor(index), status) => {
                if status.as_ref().is_ok_and(|s| s.code() == Some(2)) {
                    return Err(bad_input(format!(
                        "actor {index} refused its arguments; see {}",
                        children.log_path(Role::Actor(index)).display()
                    )));
                }
                if restarts[index] >= MAX_RESTARTS {
                    anyhow::bail!("actor {index} died {MAX_RESTARTS} times; giving up");
                }
                restarts[index] += 1;
                eprintln!(
                    "[train] actor {index} exited ({}); restarting",
                    describe(&status)
                );
                print(&json!({"event": "restarted", "role": "actor", "actor_id": index}));
                spawn_actor(launch, children, &grpc, index)?;
            }
            Event::Exited(role, status) => {
                anyhow::bail!(
                    "{} exited ({}); see {}",
                    role.name(),
                    describe(&status),
                    children.log_path(role).display()
                );
            }
        }
    }
}

/// Updates the outcome, prints the row and a progress line; true once the target is met.
fn record(
    outcome: &mut Outcome,
    row: &Value,
    wall_s: f64,
    target: Option<f64>,
    stats: &headstart_proto::v1::StatsReply,
) -> bool {
    let frames = row["frames"].as_u64().unwrap_or(0);
    let ret = row["return_mean100"].as_f64();
    outcome.updates = row["update"].as_u64().unwrap_or(outcome.updates);
    outcome.frames = frames;
    outcome.return_mean100 = ret;
    if let Some(ret) = ret {
        outcome.curve.push((frames as f64, ret));
    }
    print(&json!({"event": "update", "row": row}));
    eprintln!(
        "[train] update {} | frames {frames} | return_mean100 {:.3} | actors {} | demos {} rows | {:.0} fps | {wall_s:.0} s",
        outcome.updates,
        ret.unwrap_or(f64::NAN),
        stats.actors_alive,
        stats.demo_rows,
        frames as f64 / wall_s.max(1e-9),
    );
    let reached = matches!((target, ret), (Some(t), Some(r)) if r >= t);
    if reached && outcome.time_to_target_s.is_none() {
        outcome.time_to_target_s = Some(wall_s);
    }
    reached
}
