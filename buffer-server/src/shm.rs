//! The bulk uplink over shared memory (`--shm NAME`): actors on this host publish one
//! encoded `BulkMessage` per transport payload (finished episodes or a rollout chunk).
//! They are applied exactly like SubmitEpisodes / SubmitRollouts; the transport is
//! lossless and ordered per publisher. There is no reply channel, so a rejected message is
//! logged and counted (`headstart_shm_rejected_total`) and changes nothing.

use std::sync::Arc;

use headstart_proto::v1::{BulkMessage, bulk_message::Kind};
use headstart_transport::{Address, AnySubscriber, Subscriber, TransportError};
use prost::Message;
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
