//! The actor process: connect, follow the weights, collect and send rollouts (or evaluate),
//! heartbeat, and on any connection failure reconnect with exponential backoff. Shutdown is
//! one CancellationToken (mini-redis style); a rollout in progress finishes first.
//!
//! Rollouts and episodes go over gRPC (SubmitEpisodes, SubmitRollouts: the reply is the
//! acknowledgement), or with `ActorConfig::shm` over the buffer server's shared-memory
//! uplink, acknowledged through heartbeats ([`crate::uplink`]). Either way the episodes of
//! a rollout go before its chunk, and data is kept until acknowledged and resent after a
//! reconnect. In sync mode the last rollout is also sent again on every new connection,
//! acknowledged or not (a restarted server lost its rollout queue; it drops what it has),
//! and with `ActorConfig::state_dir` it is kept on disk with the slots' state
//! ([`crate::resume`]), so a restarted process sends it again and goes on from there.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use headstart_proto::client::retryable;
use headstart_proto::v1::{
    EpisodeBatch, EvaluationReport, Heartbeat, RolloutChunk, WatchWeightsRequest,
};
use headstart_proto::weights::Reassembler;
use headstart_transport::{AnyPublisher, Publisher};
use serde::Serialize;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use tonic::Code;

use crate::client::{Client, connect};
use crate::config::{ActorConfig, Role, SyncMode};
use crate::env::{BoxedEnv, build_env, build_level_env};
use crate::error::ActorError;
use crate::evaluate::{ActionChoice, Evaluation, evaluate_levels, spread_levels};
use crate::policy::Policy;
use crate::rng::{eval_slot_rng, slot_rng};
use crate::rollout::collect_rollout;
use crate::slots::Slots;
use crate::uplink::{Outbox, Sent};

/// What an actor did, returned when it stops.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ActorReport {
    /// Rollout chunks the server accepted.
    pub rollouts: u64,
    /// Env steps in those chunks (all envs).
    pub frames: u64,
    /// Finished episodes the server accepted.
    pub episodes: u64,
    /// Version of the last rollout or evaluation.
    pub last_version: Option<u64>,
    /// Successful connections (1 + reconnects).
    pub connections: u64,
    pub evaluations: Vec<Evaluation>,
}

/// Progress as it happens (the CLI prints each as one JSON line).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum ActorEvent {
    Connected {
        server: String,
        connection: u64,
    },
    Disconnected {
        error: String,
        retry_in_ms: u64,
    },
    Weights {
        version: u64,
    },
    /// A heartbeat the server acknowledged.
    Heartbeat {
        frames: u64,
        policy_version: u64,
        /// The newest version the server serves.
        weights_version: u64,
    },
    Rollout {
        policy_version: u64,
        sequence: u64,
        steps: u64,
        episodes: usize,
    },
    /// The slots were taken up from `--state-dir`: the last rollout was of `policy_version`.
    Resumed {
        policy_version: u64,
        next_sequence: u64,
    },
    Evaluation(Evaluation),
}

type Events = Option<mpsc::UnboundedSender<ActorEvent>>;

fn emit(events: &Events, event: ActorEvent) {
    if let Some(tx) = events {
        let _ = tx.send(event);
    }
}

/// Runs an actor until `shutdown` is cancelled or its `max_*` count is reached.
pub async fn run(
    config: ActorConfig,
    shutdown: CancellationToken,
) -> Result<ActorReport, ActorError> {
    run_with_events(config, shutdown, None).await
}

/// [`run`], reporting progress on `events`.
pub async fn run_with_events(
    config: ActorConfig,
    shutdown: CancellationToken,
    events: Events,
) -> Result<ActorReport, ActorError> {
    config.validate()?;
    let (mut env, info) = build_env(&config)?;
    env.reset()?;
    let seed = config.seed;
    let make_rng = match config.role {
        Role::Rollout { .. } => slot_rng,
        Role::Evaluator { .. } => eval_slot_rng,
    };
    let mut slots = Slots::new(
        info,
        config.actor_id,
        config.first_slot()?,
        config.num_envs,
        |slot| make_rng(seed, slot),
    );
    if config.state_dir.is_some() && env.slot_states().is_none() {
        return Err(ActorError::Config(format!(
            "--state-dir: {} cannot be restored after a restart (only MiniGrid can)",
            config.task
        )));
    }
    let restored = match (&config.role, &config.state_dir) {
        (Role::Rollout { .. }, Some(dir)) => {
            crate::resume::load(dir, &config, env.as_mut(), &mut slots)?
        }
        _ => None,
    };
    let (policies, _) = watch::channel(None);
    let mut state = State {
        worker: Some(Worker { env, slots }),
        pending: Pending::default(),
        outbox: config
            .shm
            .as_deref()
            .map(|name| Outbox::new(name, config.actor_id)),
        last_version: None,
        last_rollout: None,
        report: ActorReport::default(),
        delay: config.backoff.initial,
        initial_delay: config.backoff.initial,
        progress: Arc::new(Progress::default()),
    };
    if let Some(restored) = restored {
        tracing::info!(
            version = restored.version,
            next_sequence = restored.chunk.sequence + 1,
            "slots taken up from the state dir"
        );
        emit(
            &events,
            ActorEvent::Resumed {
                policy_version: restored.version,
                next_sequence: restored.chunk.sequence + 1,
            },
        );
        state.last_version = Some(restored.version);
        state
            .progress
            .version
            .store(restored.version, Ordering::Relaxed);
        // Sent again as any last rollout is on a new connection (the server drops a copy).
        state.last_rollout = Some((restored.episodes, restored.chunk));
    }
    loop {
        if shutdown.is_cancelled() {
            break;
        }
        match session(&config, &shutdown, &events, &policies, &mut state).await? {
            Exit::Done => break,
            Exit::Retry(error) => {
                let delay = state.delay;
                tracing::warn!(%error, retry_in_ms = delay.as_millis() as u64, "buffer server unreachable");
                emit(
                    &events,
                    ActorEvent::Disconnected {
                        error: error.to_string(),
                        retry_in_ms: delay.as_millis() as u64,
                    },
                );
                tokio::select! {
                    _ = tokio::time::sleep(delay) => {}
                    _ = shutdown.cancelled() => break,
                }
                state.delay = config.backoff.next(delay);
            }
        }
    }
    Ok(state.report)
}

/// The envs and their slot state; moved onto a blocking thread for each rollout.
struct Worker {
    env: BoxedEnv,
    slots: Slots,
}

/// Data collected but not yet accepted by the server (resent after a reconnect).
#[derive(Default)]
struct Pending {
    episodes: Option<EpisodeBatch>,
    chunk: Option<RolloutChunk>,
    /// A copy of the last rollout sent again on a new connection: not counted again.
    resend: bool,
}

#[derive(Default)]
struct Progress {
    frames: AtomicU64,
    version: AtomicU64,
}

struct State {
    worker: Option<Worker>,
    /// gRPC uplink: the rollout not yet accepted.
    pending: Pending,
    /// shm uplink: the messages not yet acknowledged (None: the uplink is gRPC).
    outbox: Option<Outbox>,
    /// Version of the last rollout collected (or evaluation run).
    last_version: Option<u64>,
    /// Sync mode: the last rollout collected (its episodes and chunk), sent again on every
    /// new connection until the next one replaces it.
    last_rollout: Option<(Option<EpisodeBatch>, RolloutChunk)>,
    report: ActorReport,
    delay: Duration,
    initial_delay: Duration,
    progress: Arc<Progress>,
}

enum Exit {
    Done,
    Retry(ActorError),
}

/// Why a session ended early: worth reconnecting, or not.
enum Failure {
    Retry(ActorError),
    Fatal(ActorError),
}

fn rpc_failure(call: &'static str, status: tonic::Status) -> Failure {
    if retryable(&status) {
        Failure::Retry(ActorError::Rejected { call, status })
    } else {
        Failure::Fatal(ActorError::Rejected { call, status })
    }
}

fn settle(failure: Failure) -> Result<Exit, ActorError> {
    match failure {
        Failure::Retry(error) => Ok(Exit::Retry(error)),
        Failure::Fatal(error) => Err(error),
    }
}

async fn session(
    config: &ActorConfig,
    shutdown: &CancellationToken,
    events: &Events,
    policies: &watch::Sender<Option<Arc<Policy>>>,
    state: &mut State,
) -> Result<Exit, ActorError> {
    let client = tokio::select! {
        client = connect(&config.server, &config.client) => client,
        _ = shutdown.cancelled() => return Ok(Exit::Done),
    };
    let client = match client {
        Ok(client) => client,
        Err(error @ ActorError::Connect { .. }) => return Ok(Exit::Retry(error)),
        Err(error) => return Err(error),
    };
    state.report.connections += 1;
    emit(
        events,
        ActorEvent::Connected {
            server: config.server.clone(),
            connection: state.report.connections,
        },
    );
    let session = shutdown.child_token();
    let _stop_tasks = session.clone().drop_guard();
    let after = policies.borrow().as_ref().map_or(0, |p| p.version());
    let mut watcher = tokio::spawn(follow_weights(
        client.clone(),
        after,
        policies.clone(),
        events.clone(),
        session.clone(),
    ));
    let mut receiver = policies.subscribe();
    match &config.role {
        Role::Rollout {
            steps,
            max_rollouts,
        } => {
            tokio::spawn(heartbeats(
                client.clone(),
                config.actor_id,
                config.heartbeat_interval,
                Arc::clone(&state.progress),
                events.clone(),
                session.clone(),
            ));
            let limits = RolloutLimits {
                steps: *steps,
                max_rollouts: *max_rollouts,
                mode: config.mode,
            };
            let mut publisher = match &state.outbox {
                Some(outbox) => match outbox.connect(state.report.connections).await {
                    Ok(publisher) => Some(publisher),
                    Err(error) => return Ok(Exit::Retry(error)),
                },
                None => None,
            };
            let exit = rollouts(
                config,
                client,
                &mut publisher,
                limits,
                shutdown,
                events,
                &mut receiver,
                &mut watcher,
                state,
            )
            .await;
            if let (Ok(Exit::Done), Some(publisher)) = (&exit, publisher) {
                // Everything was acknowledged already; this only lets the subscriber
                // release the publisher's slot at once.
                let _ = tokio::time::timeout(Duration::from_secs(1), publisher.finish()).await;
            }
            exit
        }
        Role::Evaluator {
            episodes_per_slot,
            max_evaluations,
            ..
        } => {
            evaluations(
                client,
                config,
                *episodes_per_slot,
                *max_evaluations,
                shutdown,
                events,
                &mut receiver,
                &mut watcher,
                state,
            )
            .await
        }
    }
}

/// Follows `WatchWeights` and publishes every complete version on `policies`; returns why
/// it stopped.
async fn follow_weights(
    mut client: Client,
    after: u64,
    policies: watch::Sender<Option<Arc<Policy>>>,
    events: Events,
    session: CancellationToken,
) -> Failure {
    // Weights come on the stream (not over shared memory).
    let request = WatchWeightsRequest {
        after_version: after,
        ..Default::default()
    };
    let mut stream = tokio::select! {
        reply = client.watch_weights(request) => match reply {
            Ok(reply) => reply.into_inner(),
            Err(status) => return rpc_failure("WatchWeights", status),
        },
        _ = session.cancelled() => return Failure::Retry(ActorError::Internal("session ended".into())),
    };
    let mut reassembler = Reassembler::stream();
    loop {
        let message = tokio::select! {
            message = stream.message() => message,
            _ = session.cancelled() => return Failure::Retry(ActorError::Internal("session ended".into())),
        };
        let chunk = match message {
            Ok(Some(chunk)) => chunk,
            Ok(None) => {
                return Failure::Retry(ActorError::Connect {
                    address: "WatchWeights".into(),
                    message: "the weights stream ended".into(),
                });
            }
            Err(status) => return rpc_failure("WatchWeights", status),
        };
        let published = match reassembler.push(chunk) {
            Ok(Some(published)) => published,
            Ok(None) => continue,
            Err(error) => return Failure::Fatal(ActorError::Weights(error.to_string())),
        };
        let built = tokio::task::spawn_blocking(move || {
            Policy::from_safetensors(published.version, &published.safetensors)
        })
        .await;
        match built {
            Ok(Ok(policy)) => {
                let version = policy.version();
                tracing::debug!(version, "new weights");
                policies.send_replace(Some(Arc::new(policy)));
                emit(&events, ActorEvent::Weights { version });
            }
            Ok(Err(error)) => return Failure::Fatal(error),
            Err(error) => return Failure::Fatal(error.into()),
        }
    }
}

async fn heartbeats(
    mut client: Client,
    actor_id: u32,
    every: Duration,
    progress: Arc<Progress>,
    events: Events,
    session: CancellationToken,
) {
    let mut ticks = tokio::time::interval(every);
    loop {
        tokio::select! {
            _ = ticks.tick() => {}
            _ = session.cancelled() => return,
        }
        let beat = Heartbeat {
            actor_id,
            frames: progress.frames.load(Ordering::Relaxed),
            policy_version: progress.version.load(Ordering::Relaxed),
            // Liveness only: the shm uplink asks for its acknowledgements itself.
            uplink_session: 0,
        };
        let (frames, policy_version) = (beat.frames, beat.policy_version);
        match client.heartbeat(beat).await {
            Ok(ack) => emit(
                &events,
                ActorEvent::Heartbeat {
                    frames,
                    policy_version,
                    weights_version: ack.into_inner().weights_version,
                },
            ),
            Err(status) => tracing::debug!(%status, "heartbeat failed"),
        }
    }
}

/// The newest policy, once there is one newer than `after` (any, when `after` is None);
/// None on shutdown.
async fn next_policy(
    receiver: &mut watch::Receiver<Option<Arc<Policy>>>,
    after: Option<u64>,
    watcher: &mut JoinHandle<Failure>,
    shutdown: &CancellationToken,
) -> Result<Option<Arc<Policy>>, Failure> {
    tokio::select! {
        found = receiver.wait_for(|p| p.as_ref().is_some_and(|p| after.is_none_or(|v| p.version() > v))) => {
            let policy = found.map_err(|_| Failure::Fatal(ActorError::Internal("weights channel closed".into())))?;
            Ok(policy.clone())
        }
        failure = watcher => Err(failure.unwrap_or_else(|e| Failure::Fatal(e.into()))),
        _ = shutdown.cancelled() => Ok(None),
    }
}

struct RolloutLimits {
    steps: usize,
    max_rollouts: Option<u64>,
    mode: SyncMode,
}

/// Counts an acknowledged rollout in the report (and its event); the episodes sent before
/// it were counted on their own acknowledgement.
fn account_rollout(
    state: &mut State,
    events: &Events,
    policy_version: u64,
    sequence: u64,
    steps: u64,
    episodes: u64,
) {
    state.report.rollouts += 1;
    state.report.frames += steps;
    state.report.last_version = Some(policy_version);
    state
        .progress
        .frames
        .store(state.report.frames, Ordering::Relaxed);
    state.delay = state.initial_delay;
    emit(
        events,
        ActorEvent::Rollout {
            policy_version,
            sequence,
            steps,
            episodes: episodes as usize,
        },
    );
}

/// How a session ends when a delivery fails or is cut short.
type Ended = Result<Exit, ActorError>;

/// Sends the pending rollout over gRPC, episodes first; each reply acknowledges its part.
async fn submit_grpc(
    client: &mut Client,
    shutdown: &CancellationToken,
    events: &Events,
    state: &mut State,
) -> Result<(), Ended> {
    let mut sent_episodes = 0;
    let resend = state.pending.resend;
    // Episodes first, so the demos table holds them before the learner's BC on this batch.
    if let Some(batch) = state.pending.episodes.take() {
        let count = batch.episodes.len() as u64;
        tokio::select! {
            reply = client.submit_episodes(batch.clone()) => if let Err(status) = reply {
                state.pending.episodes = Some(batch);
                return Err(settle(rpc_failure("SubmitEpisodes", status)));
            },
            _ = shutdown.cancelled() => return Err(Ok(Exit::Done)),
        }
        if !resend {
            state.report.episodes += count;
        }
        sent_episodes = count;
    }
    if let Some(chunk) = state.pending.chunk.take() {
        tokio::select! {
            reply = client.submit_rollouts(chunk.clone()) => if let Err(status) = reply {
                state.pending.chunk = Some(chunk);
                return Err(settle(rpc_failure("SubmitRollouts", status)));
            },
            _ = shutdown.cancelled() => return Err(Ok(Exit::Done)),
        }
        state.pending.resend = false;
        if resend {
            return Ok(());
        }
        let steps = u64::from(chunk.num_steps) * chunk.env_slots.len() as u64;
        account_rollout(
            state,
            events,
            chunk.policy_version,
            chunk.sequence,
            steps,
            sent_episodes,
        );
    }
    Ok(())
}

/// Sends what the outbox holds from `*next` on over shm, then waits until the server has
/// acknowledged all of it (heartbeat polls), counting each acknowledged message.
async fn submit_shm(
    client: &mut Client,
    publisher: &mut AnyPublisher,
    next: &mut u64,
    shutdown: &CancellationToken,
    events: &Events,
    state: &mut State,
) -> Result<(), Ended> {
    let mut outbox = state.outbox.take().expect("the shm uplink has an outbox");
    let progress = crate::uplink::Progress {
        frames: state.progress.frames.load(Ordering::Relaxed),
        policy_version: state.progress.version.load(Ordering::Relaxed),
    };
    let mut acknowledged = Vec::new();
    let delivered = tokio::select! {
        delivered = async {
            if *next == 0 {
                // A new connection: skip what the server applied already (before a restart too).
                acknowledged.extend(outbox.poll(client, progress).await?);
            }
            *next = outbox.send_from(publisher, *next).await?;
            outbox.confirm(client, progress, |sent| acknowledged.push(sent)).await
        } => delivered,
        _ = shutdown.cancelled() => Ok(()),
    };
    state.outbox = Some(outbox);
    for sent in acknowledged {
        match sent {
            Sent::Episodes { count } => state.report.episodes += count,
            Sent::Resent => {}
            Sent::Rollout {
                policy_version,
                chunk_sequence,
                steps,
                episodes,
            } => account_rollout(
                state,
                events,
                policy_version,
                chunk_sequence,
                steps,
                episodes,
            ),
        }
    }
    if shutdown.is_cancelled() {
        return Err(Ok(Exit::Done));
    }
    delivered.map_err(|error| match error {
        // The server refused a message for a reason a resend cannot fix.
        ActorError::Rejected { .. } => Err(error),
        error => Ok(Exit::Retry(error)),
    })
}

#[allow(clippy::too_many_arguments)] // one session's state, borrowed for its lifetime
async fn rollouts(
    config: &ActorConfig,
    mut client: Client,
    publisher: &mut Option<AnyPublisher>,
    limits: RolloutLimits,
    shutdown: &CancellationToken,
    events: &Events,
    receiver: &mut watch::Receiver<Option<Arc<Policy>>>,
    watcher: &mut JoinHandle<Failure>,
    state: &mut State,
) -> Result<Exit, ActorError> {
    // shm: a new connection asks what the server has applied, then resends the rest of the
    // outbox from its oldest message; the server drops a resent message it has counted.
    let mut next_shm = 0;
    // Sync mode: the last rollout again, unless it is still to be delivered (a restarted
    // server lost its rollout queue and waits for it; a live one drops the copy). Over shm
    // always, even behind undelivered outbox messages: the server's uplink ledger is durable
    // but its rollout queue is not, so a chunk the killed server had applied (and counted)
    // but not handed out is skipped by the outbox replay, and the learner, waiting for that
    // version's whole batch, would wait forever.
    if limits.mode == SyncMode::Sync
        && let Some((episodes, chunk)) = state.last_rollout.clone()
    {
        match state.outbox.as_mut() {
            Some(outbox) => outbox.push_resend(episodes, chunk),
            None if state.pending.chunk.is_none() => {
                state.pending = Pending {
                    episodes,
                    chunk: Some(chunk),
                    resend: true,
                };
            }
            None => {}
        }
    }
    loop {
        let rollouts_before = state.report.rollouts;
        let delivered = match publisher.as_mut() {
            Some(publisher) => {
                submit_shm(
                    &mut client,
                    publisher,
                    &mut next_shm,
                    shutdown,
                    events,
                    state,
                )
                .await
            }
            None => submit_grpc(&mut client, shutdown, events, state).await,
        };
        if let Err(ended) = delivered {
            return ended;
        }
        tracing::debug!(
            rollouts = state.report.rollouts,
            "delivered and acknowledged"
        );
        if state.report.rollouts > rollouts_before
            && limits
                .max_rollouts
                .is_some_and(|max| state.report.rollouts >= max)
        {
            return Ok(Exit::Done);
        }
        let after = match limits.mode {
            SyncMode::Sync => state.last_version,
            SyncMode::Async => None,
        };
        let policy = match next_policy(receiver, after, watcher, shutdown).await {
            Ok(Some(policy)) => policy,
            Ok(None) => return Ok(Exit::Done),
            Err(failure) => return settle(failure),
        };
        state
            .progress
            .version
            .store(policy.version(), Ordering::Relaxed);
        let mut worker = state
            .worker
            .take()
            .expect("the worker is home between rollouts");
        let steps = limits.steps;
        let saving = config.state_dir.clone().map(|dir| (dir, config.clone()));
        let (worker, collected) = tokio::task::spawn_blocking(move || {
            let collected = collect_rollout(worker.env.as_mut(), &policy, &mut worker.slots, steps)
                .and_then(|collected| {
                    // On disk before any of it is sent: a restart resends exactly this.
                    if let Some((dir, config)) = &saving {
                        let episodes = (!collected.episodes.is_empty()).then(|| EpisodeBatch {
                            episodes: collected.episodes.clone(),
                        });
                        crate::resume::save(
                            dir,
                            config,
                            worker.env.as_ref(),
                            &worker.slots,
                            collected.chunk.policy_version,
                            episodes.as_ref(),
                            &collected.chunk,
                        )?;
                    }
                    Ok(collected)
                });
            (worker, collected)
        })
        .await?;
        state.worker = Some(worker);
        let collected = collected?;
        tracing::debug!(
            version = collected.chunk.policy_version,
            episodes = collected.episodes.len(),
            "rollout collected"
        );
        state.last_version = Some(collected.chunk.policy_version);
        let episodes = (!collected.episodes.is_empty()).then(|| EpisodeBatch {
            episodes: collected.episodes,
        });
        if limits.mode == SyncMode::Sync {
            state.last_rollout = Some((episodes.clone(), collected.chunk.clone()));
        }
        match state.outbox.as_mut() {
            Some(outbox) => outbox.push_rollout(episodes, collected.chunk),
            None => {
                state.pending = Pending {
                    episodes,
                    chunk: Some(collected.chunk),
                    resend: false,
                };
            }
        }
    }
}

/// Evaluates every new version and reports each result to the server (ReportEvaluation), so
/// the learner's metrics rows carry `test_return`.
///
/// Every version plays the same `episodes_per_slot x envs` episodes: episode i on test level
/// `start + i mod count`, its actions from its own generator (`evaluate_levels`). A version's
/// test return is therefore a function of its weights and the run seed, not of how many
/// versions this evaluator skipped or played before (which depends on timing): in sync
/// mode a run's (`test_policy_version`, `test_return`) pairs repeat run to run.
#[allow(clippy::too_many_arguments)]
async fn evaluations(
    mut client: Client,
    config: &ActorConfig,
    episodes_per_slot: usize,
    max_evaluations: Option<u64>,
    shutdown: &CancellationToken,
    events: &Events,
    receiver: &mut watch::Receiver<Option<Arc<Policy>>>,
    watcher: &mut JoinHandle<Failure>,
    state: &mut State,
) -> Result<Exit, ActorError> {
    loop {
        let policy = match next_policy(receiver, state.last_version, watcher, shutdown).await {
            Ok(Some(policy)) => policy,
            Ok(None) => return Ok(Exit::Done),
            Err(failure) => return settle(failure),
        };
        let levels = spread_levels(config.levels(), episodes_per_slot * config.num_envs);
        let level_config = config.clone();
        let evaluation = tokio::task::spawn_blocking(move || {
            let results = evaluate_levels(
                &policy,
                &levels,
                level_config.num_envs,
                level_config.seed,
                ActionChoice::Sampled,
                |level| build_level_env(&level_config, level),
            )?;
            Ok::<_, ActorError>(Evaluation::of(policy.version(), &results))
        })
        .await?;
        let evaluation = evaluation?;
        tracing::info!(
            version = evaluation.policy_version,
            mean_return = evaluation.mean_return,
            success_rate = evaluation.success_rate,
            "evaluated"
        );
        state.last_version = Some(evaluation.policy_version);
        state.report.last_version = Some(evaluation.policy_version);
        state.report.evaluations.push(evaluation.clone());
        state.delay = state.initial_delay;
        let report = EvaluationReport {
            actor_id: config.actor_id,
            policy_version: evaluation.policy_version,
            episodes: evaluation.episodes as u64,
            mean_return: evaluation.mean_return,
            success_rate: evaluation.success_rate,
            mean_length: evaluation.mean_length,
        };
        emit(events, ActorEvent::Evaluation(evaluation));
        let reported = tokio::select! {
            reply = client.report_evaluation(report) => reply,
            _ = shutdown.cancelled() => return Ok(Exit::Done),
        };
        match reported {
            Ok(_) => {}
            // A server from before ReportEvaluation: the evaluation is still logged and printed.
            Err(status) if status.code() == Code::Unimplemented => {
                tracing::warn!(%status, "the server does not take evaluation reports");
            }
            // This version's report is lost; the next version is reported after reconnecting.
            Err(status) => return settle(rpc_failure("ReportEvaluation", status)),
        }
        if max_evaluations.is_some_and(|max| state.report.evaluations.len() as u64 >= max) {
            return Ok(Exit::Done);
        }
    }
}
