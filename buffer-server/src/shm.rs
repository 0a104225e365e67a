//! The bulk uplink over shared memory (`--shm NAME`): actors on this host publish one
//! encoded `BulkMessage` per transport payload (finished episodes or a rollout chunk).
//! They are applied exactly like SubmitEpisodes / SubmitRollouts; the transport is
//! lossless and ordered per publisher. There is no reply channel, so a rejected message is
//! logged and counted (`headstart_shm_rejected_total`) and changes nothing.
//!
//! Acknowledgement ([`UplinkLedger`]): a tagged message (`actor_id`, `actor_session`,
//! `sequence`) moves its actor's count of handled messages, which the actor reads back from
//! its heartbeat's `HeartbeatAck.uplink_applied` and resends, after a reconnect, only what
//! is past it; a message the ledger already counts is a resend and is dropped. The ledger
//! is rewritten (write + rename) in the data dir after every tagged message, so a restarted
//! server (kill -9 included) still knows what it applied: online episodes are durable in
//! the write-ahead log, and resending them would apply them twice. The one window left is a
//! crash between the log's fsync and the ledger's rename (microseconds): that message is
//! applied again.
//!
//! Weights go the other way for local actors that ask for it (`WatchWeightsRequest.
//! shm_subscriber`): the actor binds its own subscriber and the server publishes each new
//! version to it as encoded `WeightsChunk`s, for as long as the actor's gRPC stream is open.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use headstart_proto::v1::{BulkMessage, Weights, WeightsChunk, bulk_message::Kind};
use headstart_transport::{
    Address, AnyPublisher, AnySubscriber, Publisher, Subscriber, TransportError,
};
use prost::Message;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::service::Shared;

/// The ledger's file in the data dir.
pub const LEDGER_FILE: &str = "shm-uplink.ledger";

/// What the server has handled of one actor process's tagged messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UplinkState {
    /// `BulkMessage.actor_session` of the actor's current process.
    pub session: u64,
    /// Messages 0 .. applied-1 are handled.
    pub applied: u64,
    /// Why message `applied - 1` was rejected, if it was.
    pub rejected: Option<String>,
}

/// Per actor id, the latest session's state; persisted next to the write-ahead log.
#[derive(Debug)]
pub struct UplinkLedger {
    path: PathBuf,
    actors: Mutex<HashMap<u32, UplinkState>>,
}

impl UplinkLedger {
    /// Loads `dir/shm-uplink.ledger` (absent: empty). A file that does not parse is logged
    /// and ignored: the ledger is written by rename, so that means someone else wrote it.
    pub fn open(dir: &Path) -> Self {
        let path = dir.join(LEDGER_FILE);
        let actors = match std::fs::read_to_string(&path) {
            Ok(text) => parse_ledger(&text).unwrap_or_else(|line| {
                tracing::error!(path = %path.display(), line, "unreadable shm uplink ledger; starting empty");
                HashMap::new()
            }),
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => HashMap::new(),
            Err(error) => {
                tracing::error!(path = %path.display(), %error, "cannot read the shm uplink ledger; starting empty");
                HashMap::new()
            }
        };
        if !actors.is_empty() {
            tracing::info!(actors = actors.len(), "shm uplink ledger restored");
        }
        Self {
            path,
            actors: Mutex::new(actors),
        }
    }

    /// What the server handled of `actor_id`'s messages in `session` (0 when unknown).
    pub fn acknowledged(&self, actor_id: u32, session: u64) -> (u64, Option<String>) {
        let actors = self.actors.lock().expect("ledger lock");
        match actors.get(&actor_id) {
            Some(state) if state.session == session => (state.applied, state.rejected.clone()),
            _ => (0, None),
        }
    }

    /// True when (actor_id, session, sequence) was handled already (a resend).
    fn seen(&self, actor_id: u32, session: u64, sequence: u64) -> bool {
        let actors = self.actors.lock().expect("ledger lock");
        actors
            .get(&actor_id)
            .is_some_and(|s| s.session == session && sequence < s.applied)
    }

    /// Records message `sequence` as handled and rewrites the file.
    fn record(&self, actor_id: u32, session: u64, sequence: u64, rejected: Option<String>) {
        let text = {
            let mut actors = self.actors.lock().expect("ledger lock");
            actors.insert(
                actor_id,
                UplinkState {
                    session,
                    applied: sequence + 1,
                    rejected,
                },
            );
            format_ledger(&actors)
        };
        let temporary = self.path.with_extension("ledger.tmp");
        let written =
            std::fs::write(&temporary, text).and_then(|()| std::fs::rename(&temporary, &self.path));
        if let Err(error) = written {
            tracing::error!(path = %self.path.display(), %error, "cannot write the shm uplink ledger");
        }
    }
}

/// One line per actor: `actor_id session applied [rejection text]`.
fn format_ledger(actors: &HashMap<u32, UplinkState>) -> String {
    let mut ids: Vec<&u32> = actors.keys().collect();
    ids.sort();
    let mut text = String::new();
    for id in ids {
        let state = &actors[id];
        let reason = state.rejected.as_deref().unwrap_or("").replace('\n', " ");
        text.push_str(&format!(
            "{id} {} {} {reason}\n",
            state.session, state.applied
        ));
    }
    text
}

/// The ledger, or the first line that does not parse.
fn parse_ledger(text: &str) -> Result<HashMap<u32, UplinkState>, String> {
    let mut actors = HashMap::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let mut fields = line.splitn(4, ' ');
        let mut number = || fields.next().and_then(|f| f.parse::<u64>().ok());
        let (Some(id), Some(session), Some(applied)) = (number(), number(), number()) else {
            return Err(line.to_owned());
        };
        let id = u32::try_from(id).map_err(|_| line.to_owned())?;
        let reason = fields.next().map(str::trim).unwrap_or("");
        actors.insert(
            id,
            UplinkState {
                session,
                applied,
                rejected: (!reason.is_empty()).then(|| reason.to_owned()),
            },
        );
    }
    Ok(actors)
}

/// Binds `shm://name`; the returned subscriber is drained by [`ingest`].
pub async fn bind(name: &str) -> Result<AnySubscriber, TransportError> {
    AnySubscriber::bind(&Address::Shm(name.to_owned())).await
}

/// Applies messages until `shutdown`.
pub async fn ingest(
    mut subscriber: AnySubscriber,
    shared: Arc<Shared>,
    shutdown: CancellationToken,
) {
    loop {
        let envelope = tokio::select! {
            envelope = subscriber.recv() => envelope,
            _ = shutdown.cancelled() => return,
        };
        let Some(envelope) = envelope else { return };
        metrics::counter!("headstart_shm_bytes_total").increment(envelope.payload.len() as u64);
        let message = match BulkMessage::decode(envelope.payload) {
            Ok(message) => message,
            Err(error) => {
                reject(
                    &envelope.publisher,
                    envelope.sequence,
                    &format!("not a BulkMessage: {error}"),
                );
                continue;
            }
        };
        let (actor_id, session, sequence) =
            (message.actor_id, message.actor_session, message.sequence);
        let tagged = session != 0;
        if tagged && shared.uplink.seen(actor_id, session, sequence) {
            metrics::counter!("headstart_shm_duplicates_total").increment(1);
            tracing::debug!(actor_id, sequence, "dropped a resent shm message");
            continue;
        }
        let result = match message.kind {
            None => Err(crate::Error::invalid("kind", "not set")),
            Some(Kind::Episodes(batch)) => shared.submit_episodes(batch).await.map(|_| ()),
            Some(Kind::Rollout(chunk)) => shared.submit_rollout(*chunk).map(|_| ()),
        };
        let rejected = result.err().map(|error| {
            let message = error.to_string();
            reject(&envelope.publisher, envelope.sequence, &message);
            message
        });
        if tagged {
            shared.uplink.record(actor_id, session, sequence, rejected);
        }
    }
}

fn reject(publisher: &str, sequence: u64, error: &str) {
    metrics::counter!("headstart_shm_rejected_total").increment(1);
    tracing::warn!(publisher, sequence, error, "rejected a shm message");
}

/// Connects to an actor's weights subscriber `shm://name`.
pub async fn weights_publisher(name: &str) -> Result<AnyPublisher, TransportError> {
    AnyPublisher::connect(&Address::Shm(name.to_owned()), "buffer-server-weights").await
}

/// Publishes every version newer than `after` (0: the current one too) until the actor's
/// gRPC stream (`stream`, which carries nothing) closes, the actor's subscriber goes away,
/// or `shutdown`.
pub async fn send_weights(
    mut publisher: AnyPublisher,
    mut latest: watch::Receiver<Option<Arc<Weights>>>,
    after: u64,
    stream: mpsc::Sender<Result<WeightsChunk, tonic::Status>>,
    shutdown: CancellationToken,
) {
    let mut sent: Option<u64> = (after > 0).then_some(after);
    loop {
        let current = latest.borrow_and_update().clone();
        if let Some(weights) = current
            && sent.is_none_or(|v| weights.version > v)
        {
            for chunk in headstart_proto::weights::to_chunks(&weights) {
                if let Err(error) = publisher.send(chunk.encode_to_vec().into()).await {
                    tracing::warn!(%error, "shm weights subscriber went away");
                    return;
                }
            }
            sent = Some(weights.version);
        }
        tokio::select! {
            changed = latest.changed() => if changed.is_err() { break },
            _ = shutdown.cancelled() => break,
            _ = stream.closed() => break,
        }
    }
    let _ = publisher.finish().await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ledger_survives_a_reopen() {
        let dir = std::env::temp_dir().join(format!("headstart-ledger-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ledger = UplinkLedger::open(&dir);
        ledger.record(3, 77, 0, None);
        ledger.record(3, 77, 1, Some("obs_spec: wrong\nshape".into()));
        ledger.record(1, 5, 9, None);
        assert!(ledger.seen(3, 77, 1));
        assert!(!ledger.seen(3, 77, 2));
        assert!(!ledger.seen(3, 78, 0), "another session of actor 3");
        let reopened = UplinkLedger::open(&dir);
        assert_eq!(
            reopened.acknowledged(3, 77),
            (2, Some("obs_spec: wrong shape".into()))
        );
        assert_eq!(reopened.acknowledged(1, 5), (10, None));
        assert_eq!(reopened.acknowledged(1, 6), (0, None));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
