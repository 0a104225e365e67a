//! The actor's bulk uplink over shared memory (`headstart actor --shm NAME`, the name the
//! buffer server on this host was given with `buffer-server --shm NAME`): episodes and
//! rollout chunks go out as encoded `BulkMessage`s on a `headstart_transport` shm
//! publisher; control (connect, heartbeats, weights) stays on gRPC.
//!
//! The transport has no per-message reply, so acknowledgement is explicit:
//! - every message carries (actor_id, actor_session, sequence); the session is chosen once
//!   per process, the sequence counts 0, 1, 2, ... over all of the process's connections;
//! - the buffer server counts what it has handled per (actor_id, session) and answers it
//!   in `HeartbeatAck.uplink_applied` (and keeps it on disk, so it survives a restart);
//! - the actor keeps every message until that count passes it ([`Outbox`]), then counts it
//!   as accepted; after a reconnect it asks first and resends only what is past the count,
//!   and the server drops a message it has counted already (a resend that raced).
//!
//! Messages leave in order (episodes before the chunk of their rollout), and the actor
//! waits for the acknowledgement of a rollout before it starts the next, as it waits for
//! the SubmitRollouts reply over gRPC.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use bytes::Bytes;
use headstart_proto::v1::{BulkMessage, EpisodeBatch, Heartbeat, RolloutChunk, bulk_message};
use headstart_transport::{Address, AnyPublisher, Publisher, TransportError};
use prost::Message;

use crate::client::Client;
use crate::error::ActorError;

/// Give up on a connection when the server acknowledged nothing for this long.
const CONFIRM_PATIENCE: Duration = Duration::from_secs(60);
/// Longest pause between two acknowledgement polls.
const MAX_POLL_DELAY: Duration = Duration::from_millis(20);

/// What one message was, for the actor's report once it is acknowledged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sent {
    Episodes {
        count: u64,
    },
    Rollout {
        policy_version: u64,
        /// The chunk's own `RolloutChunk.sequence`.
        chunk_sequence: u64,
        steps: u64,
        /// Episodes sent just before it (the same rollout).
        episodes: u64,
    },
    /// A copy of a rollout already counted, sent again on a new connection.
    Resent,
}

/// What the acknowledgement polls report as the actor's liveness (they are heartbeats).
#[derive(Debug, Clone, Copy, Default)]
pub struct Progress {
    pub frames: u64,
    pub policy_version: u64,
}

#[derive(Debug)]
struct Outgoing {
    sequence: u64,
    payload: Bytes,
    sent: Sent,
}

/// Messages not yet acknowledged, in sequence order; lives as long as the actor process.
#[derive(Debug)]
pub struct Outbox {
    /// Where the buffer server's shm subscriber is.
    pub name: String,
    pub actor_id: u32,
    /// This process's `BulkMessage.actor_session` (never 0).
    pub session: u64,
    next_sequence: u64,
    unacked: VecDeque<Outgoing>,
}

/// An actor session id: the process id and the start time, which tell two lives of the
/// same actor id apart. Not randomness for the run (nothing the run computes depends on it).
fn process_session() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    (nanos ^ u64::from(std::process::id()).rotate_left(40)).max(1)
}

impl Outbox {
    pub fn new(name: &str, actor_id: u32) -> Self {
        Self {
            name: name.to_owned(),
            actor_id,
            session: process_session(),
            next_sequence: 0,
            unacked: VecDeque::new(),
        }
    }

    /// True when everything sent so far was acknowledged.
    pub fn is_empty(&self) -> bool {
        self.unacked.is_empty()
    }

    fn push(&mut self, kind: bulk_message::Kind, sent: Sent) {
        let sequence = self.next_sequence;
        self.next_sequence += 1;
        let message = BulkMessage {
            kind: Some(kind),
            actor_id: self.actor_id,
            actor_session: self.session,
            sequence,
        };
        self.unacked.push_back(Outgoing {
            sequence,
            payload: message.encode_to_vec().into(),
            sent,
        });
    }

    /// Queues one rollout: its finished episodes (if any), then its chunk.
    pub fn push_rollout(&mut self, episodes: Option<EpisodeBatch>, chunk: RolloutChunk) {
        let count = episodes.as_ref().map_or(0, |b| b.episodes.len() as u64);
        if let Some(batch) = episodes {
            self.push(
                bulk_message::Kind::Episodes(batch),
                Sent::Episodes { count },
            );
        }
        let sent = Sent::Rollout {
            policy_version: chunk.policy_version,
            chunk_sequence: chunk.sequence,
            steps: u64::from(chunk.num_steps) * chunk.env_slots.len() as u64,
            episodes: count,
        };
        self.push(bulk_message::Kind::Rollout(Box::new(chunk)), sent);
    }

    /// Queues a rollout counted already (a copy for a new connection): its
    /// acknowledgement counts nothing.
    pub fn push_resend(&mut self, episodes: Option<EpisodeBatch>, chunk: RolloutChunk) {
        if let Some(batch) = episodes {
            self.push(bulk_message::Kind::Episodes(batch), Sent::Resent);
        }
        self.push(bulk_message::Kind::Rollout(Box::new(chunk)), Sent::Resent);
    }

    fn address(&self) -> String {
        format!("shm://{}", self.name)
    }

    fn lost(&self, error: TransportError) -> ActorError {
        match error {
            // Sending it again can never fit: stop with the reason instead of retrying.
            TransportError::MessageTooLarge { .. } => ActorError::Rejected {
                call: "the shm uplink",
                status: tonic::Status::resource_exhausted(error.to_string()),
            },
            error => ActorError::Connect {
                address: self.address(),
                message: error.to_string(),
            },
        }
    }

    /// Opens a publisher for connection number `connection` of this process.
    pub async fn connect(&self, connection: u64) -> Result<AnyPublisher, ActorError> {
        // Unique per connection: the subscriber tells publishers apart by name.
        let publisher = format!("actor-{}-{:x}-{connection}", self.actor_id, self.session);
        AnyPublisher::connect(&Address::Shm(self.name.clone()), &publisher)
            .await
            .map_err(|e| self.lost(e))
    }

    /// Sends the unacknowledged messages from sequence `from` on (all of them after a
    /// reconnect); returns the next sequence to send.
    pub async fn send_from(
        &self,
        publisher: &mut AnyPublisher,
        from: u64,
    ) -> Result<u64, ActorError> {
        let mut next = from;
        for message in self.unacked.iter().filter(|m| m.sequence >= from) {
            publisher
                .send(message.payload.clone())
                .await
                .map_err(|e| self.lost(e))?;
            next = message.sequence + 1;
        }
        Ok(next.max(from))
    }

    /// The sequence the next queued message will get.
    pub fn next_sequence(&self) -> u64 {
        self.next_sequence
    }

    /// Asks the server what it has applied and drops that from the outbox; returns the
    /// acknowledged messages, oldest first.
    pub async fn poll(
        &mut self,
        client: &mut Client,
        progress: Progress,
    ) -> Result<Vec<Sent>, ActorError> {
        let beat = Heartbeat {
            actor_id: self.actor_id,
            frames: progress.frames,
            policy_version: progress.policy_version,
            uplink_session: self.session,
        };
        let ack = client
            .heartbeat(beat)
            .await
            .map_err(|status| ActorError::Connect {
                address: "Heartbeat".into(),
                message: status.to_string(),
            })?
            .into_inner();
        if !ack.uplink_rejected.is_empty() {
            return Err(ActorError::Rejected {
                call: "the shm uplink",
                status: tonic::Status::invalid_argument(format!(
                    "message {}: {}",
                    ack.uplink_applied.saturating_sub(1),
                    ack.uplink_rejected
                )),
            });
        }
        let mut acknowledged = Vec::new();
        while self
            .unacked
            .front()
            .is_some_and(|m| m.sequence < ack.uplink_applied)
        {
            let message = self.unacked.pop_front().expect("checked front");
            acknowledged.push(message.sent);
        }
        Ok(acknowledged)
    }

    /// Polls until everything queued is acknowledged (backing off from 1 ms to 20 ms);
    /// fails when nothing moves for a minute.
    pub async fn confirm(
        &mut self,
        client: &mut Client,
        progress: Progress,
        mut on_ack: impl FnMut(Sent),
    ) -> Result<(), ActorError> {
        let mut delay = Duration::from_millis(1);
        let mut progress_at = Instant::now();
        loop {
            let acknowledged = self.poll(client, progress).await?;
            if !acknowledged.is_empty() {
                progress_at = Instant::now();
                delay = Duration::from_millis(1);
            }
            acknowledged.into_iter().for_each(&mut on_ack);
            if self.unacked.is_empty() {
                return Ok(());
            }
            if progress_at.elapsed() > CONFIRM_PATIENCE {
                return Err(ActorError::Connect {
                    address: self.address(),
                    message: format!(
                        "the buffer server acknowledged none of {} messages in {} s",
                        self.unacked.len(),
                        CONFIRM_PATIENCE.as_secs()
                    ),
                });
            }
            tokio::time::sleep(delay).await;
            delay = (delay * 2).min(MAX_POLL_DELAY);
        }
    }
}
