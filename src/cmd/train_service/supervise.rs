//! The run itself: buffer server up (its `ready` line gives the address), demos submitted,
//! learner and actors started; then one progress line per learner update (the learner
//! writes `metrics.jsonl` itself, with `--run-dir`, so its rows and its checkpoint stay
//! consistent over its restarts), and everything stopped at `total_frames` (the learner
//! exits), at the target return, or on SIGINT/SIGTERM.
//!
//! Faults: a dead actor is restarted with the same id and slots; a dead learner is restarted
//! and resumes from its checkpoint in the run dir; a dead buffer server is restarted on the
//! same data dir (it restores the demos table) and port, and the learner and the actors,
//! which reconnect by themselves, carry on (the learner publishes its weights again).
//! Actors keep their slots in `actor-state/actor-<i>` (`headstart actor --state-dir`), and
//! in sync mode the learner waits for whole batches (`--require-full-batches`), so a run
//! with faults trains on the batches of the same run without them. With `--chaos` the
//! kills come from [`super::chaos`] and restarts are not limited.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use headstart_learner::service::{Collected, LearnerEvent, UpdateRow};
use serde_json::{Value, json};
use tokio_util::sync::CancellationToken;

use super::chaos::Chaos;
use super::children::{Children, Event, Role};
use super::plan;
use super::resolve::Targets;
use crate::cmd::bad_input;
use crate::cmd::collect::Threshold;
use crate::config::RunConfig;

/// A dead actor, learner or buffer server is restarted at most this many times (not
/// limited in a chaos run).
const MAX_RESTARTS: u32 = 5;
/// The run dir's folder of the actors' durable slot state, one folder per actor.
pub const ACTOR_STATE: &str = "actor-state";
/// The run dir's folder the buffer server keeps its table and logs in.
pub const BUFFER_DATA: &str = "buffer-data";
/// How long a role gets between SIGTERM and SIGKILL.
const GRACE: Duration = Duration::from_secs(10);

pub struct Launch {
    pub config: RunConfig,
    pub targets: Targets,
    pub run_dir: PathBuf,
    pub listen: String,
    pub exe: PathBuf,
    /// The buffer server's shm uplink, which every actor sends over (None: gRPC).
    pub shm: Option<String>,
    /// `headstart collect`: the learner exports the table at these training returns, and
    /// the run stops after the last.
    pub collect: Vec<Threshold>,
    /// What each collected dataset's provenance carries beside its threshold and update.
    pub provenance: Value,
    /// TLS flags of the buffer server and of every client role (empty: plain text).
    pub tls: super::tls::Planned,
    /// `--chaos`: the kill schedule.
    pub chaos: Option<Chaos>,
    /// `--resume`: the server restores the run's table (its demos were submitted by the
    /// first launch) and the learner resumes from its checkpoint.
    pub resume: bool,
}

/// What the run reached.
#[derive(Debug, Default)]
pub struct Outcome {
    pub reason: &'static str,
    pub updates: u64,
    pub frames: u64,
    pub return_mean100: Option<f64>,
    /// Finished training episodes in the last row's window, and in all.
    pub episodes_in_window: u64,
    pub episodes_total: u64,
    /// The last row's test return (the evaluator's latest whole evaluation).
    pub test_return: Option<f64>,
    /// Seconds from the learner's start to the first row at or above the target.
    pub time_to_target_s: Option<f64>,
    /// (frames, return_mean100) per update with a full window.
    pub curve: Vec<(f64, f64)>,
    /// (frames, test_return) per update with an evaluation.
    pub test_curve: Vec<(f64, f64)>,
    /// `headstart collect`: the learner's `collected` events, in order.
    pub collected: Vec<Collected>,
}

pub fn print(value: &Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{value}");
    let _ = out.flush();
}

pub async fn run(mut launch: Launch) -> anyhow::Result<Outcome> {
    let shutdown = CancellationToken::new();
    tokio::spawn(crate::cmd::cancel_on_signal(shutdown.clone()));
    let mut children = Children::new(launch.exe.clone(), launch.run_dir.join("logs"))?;
    let mut outcome = Outcome::default();
    let mut chaos = launch.chaos.take();
    let result = drive(&launch, &mut children, &shutdown, &mut outcome, &mut chaos).await;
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

/// Starts the buffer server on `listen` (its data dir is always the run's `buffer-data`).
fn spawn_server(launch: &Launch, children: &mut Children, listen: &str) -> anyhow::Result<u32> {
    let server_config = launch.run_dir.join("buffer-server.toml");
    std::fs::write(&server_config, plan::server_toml(&launch.config))
        .with_context(|| format!("writing {}", server_config.display()))?;
    let mut args = plan::server_args(
        listen,
        &launch.run_dir.join(BUFFER_DATA),
        &server_config,
        launch.shm.as_deref(),
    );
    args.extend(launch.tls.server.iter().cloned());
    children.spawn(Role::Server, &args)
}

async fn start_server(
    launch: &Launch,
    children: &mut Children,
    shutdown: &CancellationToken,
) -> anyhow::Result<Option<String>> {
    let pid = spawn_server(launch, children, &launch.listen)?;
    let Some(ready) = wait_event(children, Role::Server, "ready", shutdown).await? else {
        return Ok(None);
    };
    let grpc = ready["grpc"]
        .as_str()
        .context("the buffer server's ready line has no address")?
        .to_owned();
    print(&json!({
        "event": "spawned", "role": "buffer-server", "pid": pid, "grpc": grpc,
        "shm": launch.shm.as_ref().map(|name| format!("shm://{name}")),
    }));
    Ok(Some(grpc))
}

/// Streams the config's dataset into the server; false when interrupted by a signal.
async fn submit_demos(
    launch: &Launch,
    children: &mut Children,
    grpc: &str,
    shutdown: &CancellationToken,
) -> anyhow::Result<bool> {
    let (Some(dataset), Some(mut args)) = (
        launch.config.dataset(),
        plan::submit_args(&launch.config, grpc),
    ) else {
        return Ok(true);
    };
    args.extend(launch.tls.client.iter().cloned());
    children.spawn(Role::Submit, &args)?;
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
                    dataset.display(),
                    describe(&other),
                    children.log_path(Role::Submit).display()
                )),
            };
        }
    }
}

/// The learner, writing `metrics.jsonl` and its checkpoint into the run dir; `fresh` for
/// the run's first learner (a run dir used before may hold an older run's checkpoint), not
/// for a restarted one, which resumes.
fn spawn_learner(
    launch: &Launch,
    children: &mut Children,
    grpc: &str,
    fresh: bool,
) -> anyhow::Result<u32> {
    let mut args = plan::learner_args(&launch.config, grpc);
    args.extend(launch.tls.client.iter().cloned());
    if launch.config.actors.mode == headstart_proto::SyncMode::Sync {
        // Every actor is restarted when it dies: wait for it rather than train without it.
        args.push("--require-full-batches".into());
    }
    args.push("--run-dir".into());
    args.push(launch.run_dir.display().to_string());
    if fresh {
        args.push("--fresh".into());
    }
    if !launch.collect.is_empty() {
        let join = |items: Vec<String>| items.join(",");
        args.push("--collect-thresholds".into());
        args.push(join(
            launch.collect.iter().map(|t| t.value.to_string()).collect(),
        ));
        args.push("--collect-files".into());
        args.push(join(
            launch
                .collect
                .iter()
                .map(|t| t.file.display().to_string())
                .collect(),
        ));
        args.push("--collect-provenance".into());
        args.push(launch.provenance.to_string());
    }
    children.spawn(Role::Learner, &args)
}

/// `host:port` of a `grpc://host:port` (or `grpcs://`) address: where a restarted server
/// must listen again (the roles know only that address).
fn listen_address(grpc: &str) -> anyhow::Result<String> {
    grpc.strip_prefix("grpc://")
        .or_else(|| grpc.strip_prefix("grpcs://"))
        .map(str::to_owned)
        .with_context(|| format!("the buffer server's address {grpc:?} is not grpc://host:port"))
}

/// Counts a restart of `role`; an error once it died [`MAX_RESTARTS`] times or refused its
/// arguments (exit code 2: starting it again cannot help).
fn count_restart(
    restarts: &mut BTreeMap<Role, u32>,
    children: &Children,
    role: Role,
    status: &std::io::Result<std::process::ExitStatus>,
    unlimited: bool,
) -> anyhow::Result<()> {
    if status.as_ref().is_ok_and(|s| s.code() == Some(2)) {
        return Err(bad_input(format!(
            "{} refused its arguments; see {}",
            role.name(),
            children.log_path(role).display()
        )));
    }
    let count = restarts.entry(role).or_default();
    if *count >= MAX_RESTARTS && !unlimited {
        anyhow::bail!(
            "{} died {MAX_RESTARTS} times; giving up; see {}",
            role.name(),
            children.log_path(role).display()
        );
    }
    *count += 1;
    crate::cmd::progress::say(format!(
        "[train] {} exited ({}); restarting",
        role.name(),
        describe(status)
    ));
    Ok(())
}

fn spawn_actor(
    launch: &Launch,
    children: &mut Children,
    grpc: &str,
    index: usize,
) -> anyhow::Result<()> {
    let mut args = plan::actor_args(&launch.config, grpc, index, launch.shm.as_deref());
    args.extend(launch.tls.client.iter().cloned());
    // Procgen draws its levels inside libenv: its slots cannot be taken up again.
    if !launch.config.env.task.starts_with("procgen:") {
        args.push("--state-dir".into());
        let dir = launch
            .run_dir
            .join(ACTOR_STATE)
            .join(format!("actor-{index}"));
        args.push(dir.display().to_string());
    }
    let pid = children.spawn(Role::Actor(index), &args)?;
    print(&json!({"event": "spawned", "role": "actor", "actor_id": index, "pid": pid}));
    Ok(())
}

async fn drive(
    launch: &Launch,
    children: &mut Children,
    shutdown: &CancellationToken,
    outcome: &mut Outcome,
    chaos: &mut Option<Chaos>,
) -> anyhow::Result<()> {
    outcome.reason = "signal";
    let Some(grpc) = start_server(launch, children, shutdown).await? else {
        return Ok(());
    };
    if !launch.resume && !submit_demos(launch, children, &grpc, shutdown).await? {
        return Ok(());
    }
    let config = &launch.config;
    let started = Instant::now();
    let _bar = crate::cmd::progress::start("train", config.learner.total_frames, "frames");
    let pid = spawn_learner(launch, children, &grpc, !launch.resume)?;
    print(&json!({"event": "spawned", "role": "learner", "pid": pid}));
    for index in 0..config.actors.count {
        spawn_actor(launch, children, &grpc, index)?;
    }
    let evaluator_args =
        plan::evaluator_args(config, &grpc, config.actors.count).map(|mut args| {
            args.extend(launch.tls.client.iter().cloned());
            args
        });
    if let Some(args) = &evaluator_args {
        let pid = children.spawn(Role::Evaluator, args)?;
        print(&json!({"event": "spawned", "role": "evaluator", "pid": pid}));
    }
    let mut evaluations: Option<std::fs::File> = None;
    let mut restarts = BTreeMap::new();
    let unlimited = chaos.is_some();
    let mut next_kill = chaos
        .as_mut()
        .map(|c| tokio::time::Instant::now() + c.pause());
    loop {
        let due = next_kill;
        let kill_due = async move {
            match due {
                Some(at) => tokio::time::sleep_until(at).await,
                None => std::future::pending().await,
            }
        };
        let event = tokio::select! {
            event = children.next() => event,
            _ = kill_due => {
                let chaos = chaos.as_mut().expect("a kill is due only in a chaos run");
                if let Some(role) = chaos.pick(&children.roles())
                    && let Some(pid) = children.kill(role)
                {
                    print(&json!({
                        "event": "chaos_kill", "kill": chaos.kills, "role": role.name(),
                        "pid": pid, "after_update": outcome.updates,
                    }));
                }
                next_kill = Some(tokio::time::Instant::now() + chaos.pause());
                continue;
            }
            _ = shutdown.cancelled() => return Ok(()),
        };
        match event {
            Event::Line(Role::Learner, line) => {
                // Anything but an event line (none is expected) is not the supervisor's.
                let Ok(event) = serde_json::from_str::<LearnerEvent>(&line) else {
                    continue;
                };
                if let Some(reason) = learner_event(launch, outcome, started, event) {
                    outcome.reason = reason;
                    return Ok(());
                }
            }
            Event::Line(Role::Evaluator, line) => {
                if line.contains("\"evaluation\"") {
                    let file = match evaluations.as_mut() {
                        Some(f) => f,
                        None => evaluations.insert(
                            std::fs::OpenOptions::new()
                                .create(true)
                                .write(true)
                                .append(launch.resume)
                                .truncate(!launch.resume)
                                .open(launch.run_dir.join("evaluations.jsonl"))?,
                        ),
                    };
                    writeln!(file, "{line}")?;
                }
            }
            Event::Line(Role::Server, line) => {
                // A restarted server's `ready` line: the same address, or the roles are lost.
                if let Ok(ready) = serde_json::from_str::<Value>(&line)
                    && ready["event"] == "ready"
                {
                    if ready["grpc"] != grpc.as_str() {
                        anyhow::bail!(
                            "the restarted buffer server listens on {}, the roles know {grpc}",
                            ready["grpc"]
                        );
                    }
                    print(
                        &json!({"event": "spawned", "role": "buffer-server", "pid": children.pid(Role::Server), "grpc": grpc}),
                    );
                }
            }
            Event::Line(Role::Actor(index), line) => {
                // A restarted actor that took its slots up from its state dir says so.
                if let Ok(mut resumed) = serde_json::from_str::<Value>(&line)
                    && resumed["event"] == "resumed"
                {
                    resumed["role"] = "actor".into();
                    resumed["actor_id"] = index.into();
                    print(&resumed);
                }
            }
            Event::Line(..) => {}
            Event::Exited(Role::Learner, status) => {
                if status.as_ref().is_ok_and(|s| s.success()) {
                    outcome.reason = "total_frames";
                    return Ok(());
                }
                count_restart(&mut restarts, children, Role::Learner, &status, unlimited)?;
                print(&json!({"event": "restarted", "role": "learner"}));
                let pid = spawn_learner(launch, children, &grpc, false)?;
                print(&json!({"event": "spawned", "role": "learner", "pid": pid}));
            }
            Event::Exited(Role::Server, status) => {
                count_restart(&mut restarts, children, Role::Server, &status, unlimited)?;
                print(&json!({"event": "restarted", "role": "buffer-server"}));
                // Its `spawned` line follows its `ready` line, above.
                spawn_server(launch, children, &listen_address(&grpc)?)?;
            }
            Event::Exited(Role::Actor(index), status) => {
                count_restart(
                    &mut restarts,
                    children,
                    Role::Actor(index),
                    &status,
                    unlimited,
                )?;
                print(&json!({"event": "restarted", "role": "actor", "actor_id": index}));
                spawn_actor(launch, children, &grpc, index)?;
            }
            Event::Exited(Role::Evaluator, status) if let Some(args) = &evaluator_args => {
                // Evaluation only reads weights and reports: a dead evaluator never stops
                // training, and a fresh one picks up the latest version.
                count_restart(&mut restarts, children, Role::Evaluator, &status, unlimited)?;
                print(&json!({"event": "restarted", "role": "evaluator"}));
                let pid = children.spawn(Role::Evaluator, args)?;
                print(&json!({"event": "spawned", "role": "evaluator", "pid": pid}));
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

/// Reports one event of the learner; why the run is over, if it is.
fn learner_event(
    launch: &Launch,
    outcome: &mut Outcome,
    started: Instant,
    event: LearnerEvent,
) -> Option<&'static str> {
    match event {
        LearnerEvent::Pretrained { steps, bc_loss } => crate::cmd::progress::say(format!(
            "[train] pre-trained {steps} BC steps, loss {bc_loss:.4} ({:.0} s)",
            started.elapsed().as_secs_f64()
        )),
        // The BC-only numbers (the learner wrote the row to metrics.jsonl).
        LearnerEvent::PretrainEval(ref row) => {
            let test = match row.get("pretrain_eval_test_return").and_then(Value::as_f64) {
                Some(ret) => format!(", test levels {ret:.3}"),
                None => String::new(),
            };
            crate::cmd::progress::say(format!(
                "[train] BC only: return {:.3} on training levels{test} ({} episodes each)",
                row.get("pretrain_eval_return")
                    .and_then(Value::as_f64)
                    .unwrap_or(f64::NAN),
                row.get("pretrain_eval_episodes").unwrap_or(&Value::Null),
            ));
            print(&json!(event));
        }
        LearnerEvent::Update(row) => {
            let wall_s = started.elapsed().as_secs_f64();
            return record(outcome, &row, wall_s, launch.targets);
        }
        LearnerEvent::Collected(ref collected) => {
            crate::cmd::progress::say(format!(
                "[collect] return_mean100 {} > {} at update {} ({} frames): {} ({} episodes, {} rows)",
                json!(collected.return_mean100),
                json!(collected.threshold),
                collected.update,
                collected.frames,
                collected.file,
                collected.episodes,
                collected.rows
            ));
            let last = collected.remaining == 0;
            print(&json!(event));
            if let LearnerEvent::Collected(collected) = event {
                outcome.collected.push(collected);
            }
            if last {
                return Some("collected");
            }
        }
        LearnerEvent::Resumed { .. } | LearnerEvent::Republished { .. } => {
            let mut line = json!(event);
            line["role"] = "learner".into();
            print(&line);
        }
        LearnerEvent::Connected { .. }
        | LearnerEvent::Published { .. }
        | LearnerEvent::Stopped { .. } => {}
    }
    None
}

/// Updates the outcome, prints the row and a progress line; the target met, if one is.
/// `return_mean100` is null until 100 training episodes have finished, so a partial window
/// (the short, lucky episodes) never stops a run.
fn record(
    outcome: &mut Outcome,
    row: &UpdateRow,
    wall_s: f64,
    targets: Targets,
) -> Option<&'static str> {
    let frames = row.frames;
    let ret = row.return_mean100;
    let test = row.test_return;
    outcome.updates = row.update;
    outcome.frames = frames;
    outcome.return_mean100 = ret;
    outcome.episodes_in_window = row.episodes_in_window;
    outcome.episodes_total = row.episodes_total;
    outcome.test_return = test;
    if let Some(ret) = ret {
        outcome.curve.push((frames as f64, ret));
    }
    if let Some(test) = test {
        outcome.test_curve.push((frames as f64, test));
    }
    print(&json!({"event": "update", "row": row}));
    let window = match ret {
        Some(ret) => format!("{ret:.3}"),
        None => format!("- ({}/100 episodes)", outcome.episodes_in_window),
    };
    let test_text = test.map(|t| format!(" | test {t:.3}")).unwrap_or_default();
    crate::cmd::progress::set(
        frames,
        format!("update {} | return {window}{test_text}", outcome.updates),
    );
    // On a terminal the bar carries this; elsewhere one line per update.
    if !crate::cmd::progress::shown() {
        crate::cmd::progress::say(format!(
            "[train] update {} | frames {frames} | return_mean100 {window}{test_text} | actors {} | demos {} rows | {:.0} fps | {wall_s:.0} s",
            outcome.updates,
            row.actors_alive,
            row.demo_rows,
            frames as f64 / wall_s.max(1e-9),
        ));
    }
    let reached = if matches!((targets.train_return, ret), (Some(t), Some(r)) if r >= t) {
        Some("target_return")
    } else if matches!((targets.test_return, test), (Some(t), Some(r)) if r >= t) {
        Some("target_test_return")
    } else {
        None
    };
    if reached.is_some() && outcome.time_to_target_s.is_none() {
        outcome.time_to_target_s = Some(wall_s);
    }
    reached
}
