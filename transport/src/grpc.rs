//! The gRPC transport: each publisher is one client-streaming `Transport/Publish` call.
//!
//! Backpressure comes for free: frames go from the call's request stream into a bounded
//! queue in front of the subscriber; while that queue is full the handler stops polling the
//! stream and HTTP/2 flow control stops the publisher. A dead peer resets the connection,
//! which ends the call with an error on the other side.

use std::net::SocketAddr;

use bytes::Bytes;
use headstart_proto::v1::transport_client::TransportClient;
use headstart_proto::v1::transport_server::{Transport, TransportServer};
use headstart_proto::v1::{Frame, PublishSummary};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::CancellationToken;
use tonic::{Request, Response, Status, Streaming};

use crate::error::{MAX_MESSAGE_BYTES, validate_publisher_name};
use crate::{Envelope, TransportError};

/// Messages buffered between the network and the consumer before backpressure applies.
const SUBSCRIBER_QUEUE: usize = 32;
/// HTTP/2 flow-control windows: h2's 64 KiB default stalls a stream of 64 KiB messages on
/// every window update (measured: ~25 MB/s); a few MiB keep the pipe full on loopback.
const STREAM_WINDOW: u32 = 4 << 20;
const CONNECTION_WINDOW: u32 = 16 << 20;
/// Messages a publisher queues locally before `send` waits.
const PUBLISHER_QUEUE: usize = 8;

/// The accepted connections of `listener`, with Nagle's algorithm off. tonic's
/// `Server::builder().tcp_nodelay(..)` applies only to listeners tonic binds itself, not to
/// a pre-bound one (which tests need, to bind port 0); without this, small replies wait for
/// the peer's delayed ACK (measured: ~40 ms per unary call).
pub fn incoming(listener: tokio::net::TcpListener) -> tonic::transport::server::TcpIncoming {
    tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true))
}

/// Receives frames from any number of gRPC publishers.
pub struct GrpcSubscriber {
    local_addr: SocketAddr,
    frames: mpsc::Receiver<Envelope>,
    shutdown: CancellationToken,
    server: JoinHandle<()>,
}

impl GrpcSubscriber {
    /// Binds `host:port` (port 0 picks a free one) and starts serving.
    pub async fn bind(endpoint: &str) -> Result<Self, TransportError> {
        let listener = tokio::net::TcpListener::bind(endpoint)
            .await
            .map_err(|source| TransportError::Io {
                path: endpoint.to_string(),
                source,
            })?;
        let local_addr = listener.local_addr().map_err(|source| TransportError::Io {
            path: endpoint.to_string(),
            source,
        })?;
        let (tx, frames) = mpsc::channel(SUBSCRIBER_QUEUE);
        let shutdown = CancellationToken::new();
        let service = TransportServer::new(TransportService {
            frames: tx,
            shutdown: shutdown.clone(),
        })
        .max_decoding_message_size(MAX_MESSAGE_BYTES + 1024)
        .max_encoding_message_size(MAX_MESSAGE_BYTES + 1024);
        let stop = shutdown.clone();
        let server = tokio::spawn(async move {
            let incoming = incoming(listener);
            let result = tonic::transport::Server::builder()
                .initial_stream_window_size(Some(STREAM_WINDOW))
                .initial_connection_window_size(Some(CONNECTION_WINDOW))
                .add_service(service)
                .serve_with_incoming_shutdown(incoming, stop.cancelled_owned())
                .await;
            if let Err(error) = result {
                tracing::error!(%error, "transport gRPC server failed");
            }
        });
        Ok(Self {
            local_addr,
            frames,
            shutdown,
            server,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The next message from any publisher.
    pub async fn recv(&mut self) -> Option<Envelope> {
        self.frames.recv().await
    }
}

impl Drop for GrpcSubscriber {
    fn drop(&mut self) {
        self.shutdown.cancel();
        self.server.abort();
    }
}

struct TransportService {
    frames: mpsc::Sender<Envelope>,
    shutdown: CancellationToken,
}

#[tonic::async_trait]
impl Transport for TransportService {
    async fn publish(
        &self,
        request: Request<Streaming<Frame>>,
    ) -> Result<Response<PublishSummary>, Status> {
        let mut stream = request.into_inner();
        let mut publisher: Option<(String, u64)> = None;
        let mut expected_sequence = 0u64;
        loop {
            let frame = tokio::select! {
                frame = stream.message() => frame?,
                _ = self.shutdown.cancelled() => return Err(Status::unavailable("subscriber shutting down")),
            };
            let Some(frame) = frame else { break };
            let (name, session) = match &publisher {
                Some(identity) => identity.clone(),
                None => {
                    validate_publisher_name(&frame.publisher)
                        .map_err(|e| Status::invalid_argument(e.to_string()))?;
                    publisher = Some((frame.publisher.clone(), frame.session));
                    (frame.publisher.clone(), frame.session)
                }
            };
            // One stream is one ordered session; anything else is a broken client.
            if frame.sequence != expected_sequence {
                return Err(Status::invalid_argument(format!(
                    "publisher {name}: frame sequence {} where {expected_sequence} was expected",
                    frame.sequence
                )));
            }
            expected_sequence += 1;
            let envelope = Envelope {
                publisher: name,
                session,
                sequence: frame.sequence,
                payload: frame.payload,
            };
            // Awaiting here is the backpressure: the stream is not polled while the queue is full.
            if self.frames.send(envelope).await.is_err() {
                return Err(Status::unavailable("subscriber closed"));
            }
        }
        Ok(Response::new(PublishSummary {
            frames: expected_sequence,
        }))
    }
}

/// Streams frames to one gRPC subscriber.
pub struct GrpcPublisher {
    endpoint: String,
    name: String,
    session: u64,
    sequence: u64,
    frames: Option<mpsc::Sender<Frame>>,
    call: Option<JoinHandle<Result<PublishSummary, Status>>>,
}

impl GrpcPublisher {
    /// Opens the stream to `host:port` as `name`.
    pub async fn connect(endpoint: &str, name: &str) -> Result<Self, TransportError> {
        validate_publisher_name(name)?;
        let no_subscriber = |reason: String| TransportError::NoSubscriber {
            address: format!("grpc://{endpoint}"),
            reason,
        };
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{endpoint}"))
            .map_err(|e| no_subscriber(e.to_string()))?
            .tcp_nodelay(true)
            .initial_stream_window_size(Some(STREAM_WINDOW))
            .initial_connection_window_size(Some(CONNECTION_WINDOW))
            .connect_timeout(std::time::Duration::from_secs(5))
            .connect()
            .await
            .map_err(|e| no_subscriber(format!("{e:?}")))?;
        let mut client = TransportClient::new(channel)
            .max_decoding_message_size(MAX_MESSAGE_BYTES + 1024)
            .max_encoding_message_size(MAX_MESSAGE_BYTES + 1024);
        let (tx, rx) = mpsc::channel(PUBLISHER_QUEUE);
        let call = tokio::spawn(async move {
            client
                .publish(ReceiverStream::new(rx))
                .await
                .map(Response::into_inner)
        });
        Ok(Self {
            endpoint: endpoint.to_string(),
            name: name.to_string(),
            session: crate::probe::random_session(),
            sequence: 0,
            frames: Some(tx),
            call: Some(call),
        })
    }

    /// Queues one message; waits while the subscriber is behind.
    pub async fn send(&mut self, payload: Bytes) -> Result<(), TransportError> {
        if payload.len() > MAX_MESSAGE_BYTES {
            return Err(TransportError::MessageTooLarge {
                len: payload.len(),
                limit: MAX_MESSAGE_BYTES,
            });
        }
        let frame = Frame {
            // The identity travels on the first frame only.
            publisher: if self.sequence == 0 {
                self.name.clone()
            } else {
                String::new()
            },
            session: self.session,
            sequence: self.sequence,
            payload,
        };
        let frames = self
            .frames
            .as_ref()
            .ok_or_else(|| self.gone("publisher already failed".into()))?;
        if frames.send(frame).await.is_err() {
            // The request stream was dropped: the call has ended, so its status says why.
            self.frames = None;
            let reason = match self.call_outcome().await {
                Ok(_) => "call ended early".to_string(),
                Err(reason) => reason,
            };
            return Err(self.gone(reason));
        }
        self.sequence += 1;
        Ok(())
    }

    /// Closes the stream and waits for the subscriber's count of received messages.
    pub async fn finish(mut self) -> Result<u64, TransportError> {
        drop(self.frames.take());
        let summary = self
            .call_outcome()
            .await
            .map_err(|reason| self.gone(reason))?;
        if summary.frames != self.sequence {
            return Err(TransportError::Incomplete {
                sent: self.sequence,
                confirmed: summary.frames,
            });
        }
        Ok(summary.frames)
    }

    /// Waits for the call to end (once; later calls report it as already ended).
    async fn call_outcome(&mut self) -> Result<PublishSummary, String> {
        match self.call.take() {
            None => Err("stream already ended".to_string()),
            Some(call) => match call.await {
                Ok(Ok(summary)) => Ok(summary),
                Ok(Err(status)) => Err(format!("{}: {}", status.code(), status.message())),
                Err(join) => Err(join.to_string()),
            },
        }
    }

    fn gone(&self, reason: String) -> TransportError {
        TransportError::SubscriberGone {
            address: format!("grpc://{}", self.endpoint),
            reason,
        }
    }
}

impl Drop for GrpcPublisher {
    fn drop(&mut self) {
        if let Some(call) = &self.call {
            call.abort();
        }
    }
}
