//! Bulk message channels behind one trait: many publishers stream opaque frames (encoded
//! protobuf messages) into one subscriber, selected by address.
//!
//! - `grpc://host:port`: tonic client-streaming RPC (`headstart.v1.Transport/Publish`),
//!   works across hosts.
//! - `shm://<name>`: iceoryx2 publish-subscribe on one host, zero-copy into the subscriber,
//!   woken by iceoryx2 events (never busy-polling).
//!
//! The contract both meet (tested against real processes in `tests/transport.rs`):
//! no message lost or reordered per publisher; backpressure instead of loss when the
//! consumer is slow; at least 64 publishers on one subscriber; a clear error, not a hang,
//! when the peer dies; a restarted publisher is accepted again; stale shared memory left by
//! a killed process is cleaned when a subscriber starts.

mod address;
mod error;
pub mod grpc;
pub mod probe;
pub mod shm;

use std::future::Future;

use bytes::Bytes;

pub use address::Address;
pub use error::TransportError;

/// One message as the subscriber receives it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Envelope {
    /// The publisher's name, as given to `connect`.
    pub publisher: String,
    /// Random per publisher connection: a restarted publisher has a new session.
    pub session: u64,
    /// 0, 1, 2, ... per session, without gaps.
    pub sequence: u64,
    /// The message bytes.
    pub payload: Bytes,
}

/// The sending end of a bulk channel.
pub trait Publisher: Send {
    /// Queues one message. Waits (backpressure) while the subscriber is behind; fails with a
    /// clear error when the subscriber is gone.
    fn send(&mut self, payload: Bytes) -> impl Future<Output = Result<(), TransportError>> + Send;
    /// Flushes and closes the stream; returns how many messages the subscriber confirmed.
    /// Only messages confirmed here (or by a reply of the application protocol) count as
    /// acknowledged.
    fn finish(self) -> impl Future<Output = Result<u64, TransportError>> + Send;
}

/// The receiving end of a bulk channel.
pub trait Subscriber: Send {
    /// The next message from any publisher; `None` once the subscriber is shut down.
    fn recv(&mut self) -> impl Future<Output = Option<Envelope>> + Send;
}

/// A publisher of either transport, chosen by the address scheme.
pub enum AnyPublisher {
    Grpc(grpc::GrpcPublisher),
    Shm(shm::ShmPublisher),
}

impl AnyPublisher {
    /// Connects to the subscriber at `address` as `publisher` (a name unique among that
    /// subscriber's publishers, at most 48 bytes).
    pub async fn connect(address: &Address, publisher: &str) -> Result<Self, TransportError> {
        Ok(match address {
            Address::Grpc(endpoint) => {
                Self::Grpc(grpc::GrpcPublisher::connect(endpoint, publisher).await?)
            }
            Address::Shm(name) => Self::Shm(shm::ShmPublisher::connect(name, publisher).await?),
        })
    }
}

impl Publisher for AnyPublisher {
    async fn send(&mut self, payload: Bytes) -> Result<(), TransportError> {
        match self {
            Self::Grpc(inner) => inner.send(payload).await,
            Self::Shm(inner) => inner.send(payload).await,
        }
    }

    async fn finish(self) -> Result<u64, TransportError> {
        match self {
            Self::Grpc(inner) => inner.finish().await,
            Self::Shm(inner) => inner.finish().await,
        }
    }
}

/// A subscriber of either transport, chosen by the address scheme.
pub enum AnySubscriber {
    Grpc(grpc::GrpcSubscriber),
    Shm(shm::ShmSubscriber),
}

impl AnySubscriber {
    /// Starts receiving at `address` (`grpc://127.0.0.1:0` binds a free port; see
    /// [`AnySubscriber::address`] for the one chosen).
    pub async fn bind(address: &Address) -> Result<Self, TransportError> {
        Ok(match address {
            Address::Grpc(endpoint) => Self::Grpc(grpc::GrpcSubscriber::bind(endpoint).await?),
            Address::Shm(name) => Self::Shm(shm::ShmSubscriber::bind(name)?),
        })
    }

    /// The address publishers should connect to.
    pub fn address(&self) -> Address {
        match self {
            Self::Grpc(inner) => Address::Grpc(inner.local_addr().to_string()),
            Self::Shm(inner) => Address::Shm(inner.name().to_string()),
        }
    }
}

impl Subscriber for AnySubscriber {
    async fn recv(&mut self) -> Option<Envelope> {
        match self {
            Self::Grpc(inner) => inner.recv().await,
            Self::Shm(inner) => inner.recv().await,
        }
    }
}
