//! The `headstart.v1.BufferServer` gRPC service over the shared tables.

use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::Stream;
use headstart_proto::v1::buffer_server_server::BufferServer;
use headstart_proto::v1::{
    ActorIdLease, DemoBatch, Episode, EpisodeBatch, EvaluationAck, EvaluationReport,
    ExportDemosRequest, Heartbeat, HeartbeatAck, LeaseActorIdRequest, NextRolloutRequest, ObsDtype,
    ObsSpec, PublishAck, RolloutBatch, RolloutChunk, SampleDemosRequest, SnapshotReply,
    SnapshotRequest, StatsReply, StatsRequest, SubmitAck, WatchWeightsRequest, WeightsChunk,
};
use headstart_proto::window::ReturnWindow;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::CancellationToken;
use tonic::{Request, Response, Status, Streaming};

use crate::auth;
use crate::config::{ServerConfig, SyncMode};
use crate::demos::{DemoTable, InsertOutcome, Origin, TableError, score};
use crate::error::Error;
use crate::lease::{LeaseError, Leases};
use crate::rollouts::RolloutQueue;
use crate::roster::Roster;
use crate::store::DemoStore;
use crate::verify::DemoVerifier;
use crate::weights::{Incoming, WeightsTable};

/// Largest BC batch one SampleDemos call may ask for.
pub const MAX_SAMPLE_BATCH: u32 = 1 << 20;

/// Everything the handlers share.
#[derive(Debug)]
pub struct Shared {
    pub config: ServerConfig,
    pub store: DemoStore,
    pub rollouts: RolloutQueue,
    pub weights: WeightsTable,
    actors: Mutex<Roster>,
    /// Actor ids leased to holders (LeaseActorId); taken before `actors` when both are.
    leases: Mutex<Leases>,
    /// The last 100 finished online training episodes (`return_mean100`).
    online_returns: Mutex<ReturnWindow>,
    /// The evaluator's report of the newest policy version (ReportEvaluation); not durable:
    /// the evaluator reports again after the next version.
    latest_evaluation: Mutex<Option<EvaluationReport>>,
    /// Episodes accepted since start (any path), for benchmarks and logs.
    pub accepted_episodes: AtomicU64,
    /// What the shm uplink has applied of each actor's tagged messages (heartbeat acks).
    pub uplink: crate::shm::UplinkLedger,
    pub shutdown: CancellationToken,
    /// Replays offline demonstrations before they are accepted.
    verifier: Option<Arc<dyn DemoVerifier>>,
}

impl Shared {
    pub fn new(config: ServerConfig, store: DemoStore, shutdown: CancellationToken) -> Self {
        let uplink = crate::shm::UplinkLedger::open(store.dir());
        let leases = Leases::new(Duration::from_secs(config.lease_timeout_s), Instant::now());
        // Sync mode: the window as the data dir's commits left it (empty on a first start).
        let window = store.committed_window();
        Self {
            rollouts: RolloutQueue::new(config.rollouts.clone()),
            config,
            store,
            weights: WeightsTable::default(),
            actors: Mutex::new(Roster::default()),
            leases: Mutex::new(leases),
            online_returns: Mutex::new(window),
            latest_evaluation: Mutex::new(None),
            accepted_episodes: AtomicU64::new(0),
            uplink,
            shutdown,
            verifier: None,
        }
    }

    /// Offline demonstrations are replayed by `verifier` before they are accepted.
    pub fn with_verifier(mut self, verifier: Option<Arc<dyn DemoVerifier>>) -> Self {
        self.verifier = verifier;
        self
    }

    /// Applies finished online episodes (gRPC SubmitEpisodes and the shm uplink).
    pub async fn submit_episodes(
        self: &Arc<Self>,
        batch: EpisodeBatch,
    ) -> Result<SubmitAck, Error> {
        if self.stages_online_episodes() {
            // Their returns count when they are committed, in canonical order.
            return self.stage(batch.episodes).await;
        }
        let returns: Vec<f64> = batch
            .episodes
            .iter()
            .map(|e| score::extrinsic(&e.rewards))
            .collect();
        let ack = self.submit(batch.episodes, Origin::Online).await?;
        self.record_returns(returns);
        Ok(ack)
    }

    /// Adds finished online episodes' returns to the window `return_mean100` averages.
    fn record_returns(&self, returns: Vec<f64>) {
        let mut recent = self.online_returns.lock().expect("returns lock");
        for r in returns {
            // Every task here rewards only success (MiniGrid's 1 - 0.9 t/t_max, Procgen's
            // level-complete bonus), so a positive return is a success.
            recent.push(r, r > 0.0);
        }
    }

    /// Sync mode, once a learner has published weights (or, after a restart, once the data
    /// dir shows a version cycle: staged or committed episodes): online episodes wait for
    /// their version's commit (arrival order across actors must not shape the table; a
    /// restarted server sees actors resend before the learner publishes again). Before any
    /// weights there is no version cycle, and async mode keeps arrival order.
    fn stages_online_episodes(&self) -> bool {
        self.config.rollouts.mode == SyncMode::Sync
            && (self.weights.latest().is_some() || self.store.has_version_cycle())
    }

    async fn stage(self: &Arc<Self>, episodes: Vec<Episode>) -> Result<SubmitAck, Error> {
        self.store_episodes(move |store| store.stage(episodes))
            .await
    }

    /// Sync mode: version `version`'s rollout batch was handed to the learner, so every
    /// episode of that version is staged (an actor submits its episodes before its chunk);
    /// they enter the table now, before the learner's BC for that version samples.
    pub async fn commit_online_episodes(self: &Arc<Self>, version: u64) -> Result<(), Error> {
        if self.config.rollouts.mode != SyncMode::Sync {
            return Ok(());
        }
        let shared = Arc::clone(self);
        // The returns enter the window in the same blocking task as the commit: a learner
        // that dies mid-call drops this future, never the task, so the window cannot miss
        // what the table took (its restart asks again, and the commit is then a no-op).
        tokio::task::spawn_blocking(move || {
            let committed = shared.store.commit_through(version)?;
            shared.record_returns(committed.returns);
            Ok::<_, Error>(())
        })
        .await
        .map_err(|e| Error::Internal(format!("commit task failed: {e}")))??;
        Ok(())
    }

    async fn submit(
        self: &Arc<Self>,
        episodes: Vec<Episode>,
        origin: Origin,
    ) -> Result<SubmitAck, Error> {
        let verifier = match origin {
            Origin::Offline => self.verifier.clone(),
            Origin::Online => None,
        };
        self.store_episodes(move |store| {
            if let Some(verifier) = verifier {
                replay_all(verifier.as_ref(), &episodes)?;
            }
            store.submit(episodes, origin)
        })
        .await
    }

    /// Runs a store write (it fsyncs) off the async threads and acknowledges what it took.
    async fn store_episodes(
        self: &Arc<Self>,
        write: impl FnOnce(&DemoStore) -> Result<InsertOutcome, Error> + Send + 'static,
    ) -> Result<SubmitAck, Error> {
        let shared = Arc::clone(self);
        let outcome = tokio::task::spawn_blocking(move || write(&shared.store))
            .await
            .map_err(|e| Error::Internal(format!("submit task failed: {e}")))??;
        self.accepted_episodes
            .fetch_add(outcome.episodes, Ordering::Relaxed);
        Ok(SubmitAck {
            accepted: outcome.episodes,
            rows: outcome.rows,
        })
    }

    /// Validates and queues a rollout chunk (gRPC SubmitRollouts and the shm uplink).
    pub fn submit_rollout(&self, chunk: RolloutChunk) -> Result<SubmitAck, Error> {
        self.store.with_validator(|validator| {
            let schema = validator.check_rollout(&chunk)?;
            if let Some(schema) = schema {
                validator.adopt(schema);
            }
            Ok::<_, Error>(())
        })?;
        let rows = u64::from(chunk.num_steps) * chunk.env_slots.len() as u64;
        // A resend (acknowledged before) is acknowledged again and changes nothing.
        if self.rollouts.push(chunk) {
            metrics::counter!("headstart_rollout_steps_total").increment(rows);
        }
        Ok(SubmitAck { accepted: 1, rows })
    }
}

/// Every episode of a call replays, or the call is refused naming the first that does not.
fn replay_all(verifier: &dyn DemoVerifier, episodes: &[Episode]) -> Result<(), Error> {
    for (index, episode) in episodes.iter().enumerate() {
        if let Err(unverified) = verifier.verify(episode) {
            let at = match unverified.step {
                Some(step) => format!("episode {index}, step {step}"),
                None => format!("episode {index}"),
            };
            return Err(Error::invalid(
                at,
                format!(
                    "does not replay on level {}: {}",
                    episode.level_seed, unverified.problem
                ),
            ));
        }
    }
    Ok(())
}

/// The tonic service.
#[derive(Debug, Clone)]
pub struct BufferService {
    shared: Arc<Shared>,
}

impl BufferService {
    pub fn new(shared: Arc<Shared>) -> Self {
        Self { shared }
    }
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send>>;

#[tonic::async_trait]
impl BufferServer for BufferService {
    async fn submit_episodes(
        &self,
        request: Request<EpisodeBatch>,
    ) -> Result<Response<SubmitAck>, Status> {
        auth::require(&request)?;
        let ack = self.shared.submit_episodes(request.into_inner()).await?;
        Ok(Response::new(ack))
    }

    async fn submit_rollouts(
        &self,
        request: Request<RolloutChunk>,
    ) -> Result<Response<SubmitAck>, Status> {
        auth::require(&request)?;
        Ok(Response::new(
            self.shared.submit_rollout(request.into_inner())?,
        ))
    }

    async fn next_rollout(
        &self,
        request: Request<NextRolloutRequest>,
    ) -> Result<Response<RolloutBatch>, Status> {
        auth::require(&request)?;
        let request = request.into_inner();
        if request.steps == 0 {
            return Err(Status::invalid_argument("steps: must be at least 1"));
        }
        let timeout_ms = match request.timeout_ms {
            0 => self.shared.config.rollouts.timeout_ms,
            ms => u64::from(ms),
        };
        let batch = self
            .shared
            .rollouts
            .next(
                request.version,
                request.steps as usize,
                Duration::from_millis(timeout_ms),
                request.require_full,
                &self.shared.shutdown,
            )
            .await;
        // A `require_full` request that timed out took nothing: the version's episodes wait
        // for its whole batch (a missing actor's episodes are still to come).
        if !(request.require_full && batch.timed_out) {
            self.shared.commit_online_episodes(request.version).await?;
        }
        Ok(Response::new(batch))
    }

    async fn submit_demos(
        &self,
        request: Request<Streaming<Episode>>,
    ) -> Result<Response<SubmitAck>, Status> {
        auth::require(&request)?;
        let mut stream = request.into_inner();
        // Reject early, naming the episode, without waiting for the rest of the stream;
        // the store re-checks the whole call under its writer lock before applying it.
        let validator = self.shared.store.validator();
        let mut candidate = None;
        let mut episodes = Vec::new();
        let mut bytes = 0;
        while let Some(episode) = stream.message().await? {
            validator
                .check_episode(episodes.len(), &episode, &mut candidate)
                .map_err(Error::from)?;
            bytes += episode.observations.len();
            validator
                .check_call_size(episodes.len() + 1, bytes)
                .map_err(Error::from)?;
            episodes.push(episode);
        }
        let ack = self.shared.submit(episodes, Origin::Offline).await?;
        Ok(Response::new(ack))
    }

    async fn sample_demos(
        &self,
        request: Request<SampleDemosRequest>,
    ) -> Result<Response<DemoBatch>, Status> {
        auth::require(&request)?;
        let request = request.into_inner();
        if request.batch_size == 0 || request.batch_size > MAX_SAMPLE_BATCH {
            return Err(Status::invalid_argument(format!(
                "batch_size: {} is not in 1..={MAX_SAMPLE_BATCH}",
                request.batch_size
            )));
        }
        let seeds = if request.seeds.is_empty() {
            vec![request.seed]
        } else {
            request.seeds
        };
        let rows = u64::from(request.batch_size) * seeds.len() as u64;
        if rows > u64::from(MAX_SAMPLE_BATCH) {
            return Err(Status::invalid_argument(format!(
                "seeds: {} draws of batch_size {} are {rows} rows, more than {MAX_SAMPLE_BATCH}",
                seeds.len(),
                request.batch_size
            )));
        }
        let (observations, actions) = self
            .shared
            .store
            .with_table(|table| {
                let (mut observations, mut actions) = (Vec::new(), Vec::new());
                for &seed in &seeds {
                    let (obs, acts) = table.sample(request.batch_size as usize, seed)?;
                    observations.extend_from_slice(&obs);
                    actions.extend_from_slice(&acts);
                }
                Ok::<_, TableError>((observations, actions))
            })
            .map_err(Error::from)?;
        metrics::counter!("headstart_demos_sampled_rows_total").increment(actions.len() as u64);
        let shape = self
            .shared
            .store
            .validator()
            .schema()
            .map(|s| s.obs_shape.clone())
            .unwrap_or_default();
        Ok(Response::new(DemoBatch {
            obs_spec: Some(ObsSpec {
                shape,
                dtype: ObsDtype::U8 as i32,
            }),
            observations: observations.into(),
            actions: actions.into(),
        }))
    }

    async fn publish_weights(
        &self,
        request: Request<Streaming<WeightsChunk>>,
    ) -> Result<Response<PublishAck>, Status> {
        auth::require(&request)?;
        let mut stream = request.into_inner();
        let mut incoming = Incoming::default();
        while let Some(chunk) = stream.message().await? {
            incoming.push(chunk).map_err(Error::from)?;
        }
        let weights = incoming.finish().map_err(Error::from)?;
        let version = self.shared.weights.publish(weights).map_err(Error::from)?;
        Ok(Response::new(PublishAck { version }))
    }

    type WatchWeightsStream = BoxStream<WeightsChunk>;

    async fn watch_weights(
        &self,
        request: Request<WatchWeightsRequest>,
    ) -> Result<Response<Self::WatchWeightsStream>, Status> {
        auth::require(&request)?;
        let request = request.into_inner();
        let after = request.after_version;
        let mut latest = self.shared.weights.subscribe();
        let shutdown = self.shared.shutdown.clone();
        let (tx, rx) = mpsc::channel(4);
        if !request.shm_subscriber.is_empty() {
            let publisher = crate::shm::weights_publisher(&request.shm_subscriber)
                .await
                .map_err(|e| {
                    Status::failed_precondition(format!(
                        "shm_subscriber {:?}: {e}",
                        request.shm_subscriber
                    ))
                })?;
            tokio::spawn(crate::shm::send_weights(
                publisher, latest, after, tx, shutdown,
            ));
            return Ok(Response::new(Box::pin(ReceiverStream::new(rx))));
        }
        tokio::spawn(async move {
            // `after_version == 0` asks for whatever is served now, version 0 included.
            let mut sent: Option<u64> = (after > 0).then_some(after);
            loop {
                let current = latest.borrow_and_update().clone();
                if let Some(weights) = current
                    && sent.is_none_or(|v| weights.version > v)
                {
                    for chunk in headstart_proto::weights::to_chunks(&weights) {
                        if tx.send(Ok(chunk)).await.is_err() {
                            return; // the actor went away
                        }
                    }
                    sent = Some(weights.version);
                }
                tokio::select! {
                    changed = latest.changed() => if changed.is_err() { return },
                    _ = shutdown.cancelled() => return,
                    _ = tx.closed() => return,
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn stats(&self, _request: Request<StatsRequest>) -> Result<Response<StatsReply>, Status> {
        let demos = self.shared.store.stats();
        let (queued, dropped) = self.shared.rollouts.counts();
        let timeout = Duration::from_secs(self.shared.config.heartbeat_timeout_s);
        let (alive, frames) = {
            let actors = self.shared.actors.lock().expect("actors lock");
            (actors.alive(timeout, Instant::now()), actors.frames())
        };
        let (return_mean100, success_rate100, episodes_in_window, episodes_total) = {
            let recent = self.shared.online_returns.lock().expect("returns lock");
            (
                recent.mean_return(),
                recent.success_rate(),
                recent.len() as u64,
                recent.total,
            )
        };
        Ok(Response::new(StatsReply {
            demo_episodes: demos.episodes,
            demo_rows: demos.rows,
            demo_levels: demos.levels,
            demo_mean_return: demos.mean_return,
            demo_mean_length: demos.mean_length,
            rollout_chunks_queued: queued,
            rollout_chunks_dropped: dropped,
            weights_version: self.shared.weights.version(),
            frames,
            actors_alive: alive,
            return_mean100,
            success_rate100,
            episodes_in_window,
            episodes_total,
            distinct_observations: demos.distinct_observations,
            weights_served: self.shared.weights.latest().is_some(),
            latest_evaluation: *self
                .shared
                .latest_evaluation
                .lock()
                .expect("evaluation lock"),
        }))
    }

    async fn snapshot(
        &self,
        request: Request<SnapshotRequest>,
    ) -> Result<Response<SnapshotReply>, Status> {
        auth::require(&request)?;
        let shared = Arc::clone(&self.shared);
        let (path, bytes) = tokio::task::spawn_blocking(move || shared.store.snapshot())
            .await
            .map_err(|e| Status::internal(format!("snapshot task failed: {e}")))?
            .map_err(|e| Status::internal(e.to_string()))?;
        Ok(Response::new(SnapshotReply {
            path: path.display().to_string(),
            bytes,
        }))
    }

    type ExportDemosStream = BoxStream<Episode>;

    async fn export_demos(
        &self,
        request: Request<ExportDemosRequest>,
    ) -> Result<Response<Self::ExportDemosStream>, Status> {
        auth::require(&request)?;
        let request = request.into_inner();
        let max = match request.max_episodes {
            0 => usize::MAX,
            n => n as usize,
        };
        let episodes: Vec<Result<Episode, Status>> = self.shared.store.with_table(|table| {
            table
                .episodes()
                .filter(|(_, s)| !request.complete_only || s.kept_rows == s.profile.steps)
                .take(max)
                .map(|(_, s)| Ok(DemoTable::export(s)))
                .collect()
        });
        Ok(Response::new(Box::pin(tokio_stream::iter(episodes))))
    }

    async fn heartbeat(
        &self,
        request: Request<Heartbeat>,
    ) -> Result<Response<HeartbeatAck>, Status> {
        auth::require(&request)?;
        let beat = request.into_inner();
        self.shared.actors.lock().expect("actors lock").beat(
            beat.actor_id,
            beat.frames,
            Instant::now(),
        );
        // Actors on the shm uplink learn here what the server applied of their messages.
        let (uplink_applied, uplink_rejected) = match beat.uplink_session {
            0 => (0, None),
            session => self.shared.uplink.acknowledged(beat.actor_id, session),
        };
        Ok(Response::new(HeartbeatAck {
            weights_version: self.shared.weights.version(),
            uplink_applied,
            uplink_rejected: uplink_rejected.unwrap_or_default(),
        }))
    }

    async fn lease_actor_id(
        &self,
        request: Request<LeaseActorIdRequest>,
    ) -> Result<Response<ActorIdLease>, Status> {
        auth::require(&request)?;
        let request = request.into_inner();
        // Just after a start the running actors have not beaten yet: their ids would look
        // free. Wait until they had a lease timeout to come back.
        let grace = self
            .shared
            .leases
            .lock()
            .expect("leases lock")
            .grace_left(Instant::now());
        if !grace.is_zero() {
            tokio::select! {
                _ = tokio::time::sleep(grace) => {}
                _ = self.shared.shutdown.cancelled() => {
                    return Err(Status::unavailable("the buffer server is shutting down"));
                }
            }
        }
        let mut leases = self.shared.leases.lock().expect("leases lock");
        let roster = self.shared.actors.lock().expect("actors lock");
        let granted = leases.grant(&request.holder, request.max, &roster, Instant::now());
        let timeout_ms = leases.timeout().as_millis() as u64;
        match granted {
            Ok(actor_id) => {
                tracing::info!(actor_id, holder = %request.holder, "actor id leased");
                Ok(Response::new(ActorIdLease {
                    actor_id,
                    timeout_ms,
                }))
            }
            // Transient: a silent holder's id comes free after the timeout.
            Err(full @ LeaseError::Full { .. }) => Err(Status::unavailable(full.to_string())),
            Err(bad) => Err(Status::invalid_argument(bad.to_string())),
        }
    }

    async fn report_evaluation(
        &self,
        request: Request<EvaluationReport>,
    ) -> Result<Response<EvaluationAck>, Status> {
        auth::require(&request)?;
        let report = request.into_inner();
        if !report.mean_return.is_finite() || !(0.0..=1.0).contains(&report.success_rate) {
            return Err(Status::invalid_argument(format!(
                "evaluation of version {}: mean_return {} must be finite and success_rate {} in 0..=1",
                report.policy_version, report.mean_return, report.success_rate
            )));
        }
        let mut latest = self
            .shared
            .latest_evaluation
            .lock()
            .expect("evaluation lock");
        // A late report of an older version does not replace a newer one.
        if latest
            .as_ref()
            .is_none_or(|held| report.policy_version >= held.policy_version)
        {
            *latest = Some(report);
        }
        let held = latest.as_ref().map_or(0, |r| r.policy_version);
        Ok(Response::new(EvaluationAck {
            latest_policy_version: held,
        }))
    }
}
