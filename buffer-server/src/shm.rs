//! The bulk uplink over shared memory (`--shm NAME`): actors on this host publish one
//! encoded `BulkMessage` per transport payload (finished episodes or a rollout chunk).
//! They are applied exactly like SubmitEpisodes / SubmitRollouts; the transport is
//! lossless and ordered per publisher. There is no reply channel, so a rejected message is
//! logged and counted (`headstart_shm_rejected_total`) and changes nothing.
//!
//! Weights go the other way for local actors that ask for it (`WatchWeightsRequest.
//! shm_subscriber`): the actor binds its own subscriber and the server publishes each new
//! version to it as encoded `WeightsChunk`s, for as long as the actor's gRPC stream is open.

use std::sync::Arc;

use headstart_proto::v1::{BulkMessage, Weights, WeightsChunk, bulk_message::Kind};
use headstart_transport::{
    Address, AnyPublisher, AnySubscriber, Publisher, Subscriber, TransportError,
};
use prost::Message;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::service::Shared;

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
        let result = match BulkMessage::decode(envelope.payload) {
            Err(error) => Err(tonic::Status::invalid_argument(format!(
                "not a BulkMessage: {error}"
            ))),
            Ok(BulkMessage { kind: None }) => Err(tonic::Status::invalid_argument("kind: not set")),
            Ok(BulkMessage {
                kind: Some(Kind::Episodes(batch)),
            }) => shared.submit_episodes(batch).await.map(|_| ()),
            Ok(BulkMessage {
                kind: Some(Kind::Rollout(chunk)),
            }) => shared.submit_rollout(*chunk).map(|_| ()),
        };
        if let Err(status) = result {
            metrics::counter!("headstart_shm_rejected_total").increment(1);
            tracing::warn!(
                publisher = %envelope.publisher,
                sequence = envelope.sequence,
                error = %status.message(),
                "rejected a shm message"
            );
        }
    }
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
            for chunk in crate::weights::to_chunks(&weights) {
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
