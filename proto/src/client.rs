//! Connecting to a buffer server (the one client every role uses): `grpc://host:port` (or `host:port`, `http://host:port`)
//! with the 64 MiB message limits on both directions, and an optional bearer token; which
//! failed calls are worth retrying ([`retryable`]) and how long to wait between attempts
//! ([`Backoff`]).

use std::time::Duration;

use crate::MAX_MESSAGE_BYTES;
use crate::v1::buffer_server_client::BufferServerClient;
use tonic::metadata::AsciiMetadataValue;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

/// A client whose calls carry the token (when one is given).
pub type Client = BufferServerClient<InterceptedService<Channel, TokenInterceptor>>;

/// Adds `authorization: Bearer <token>` to every call.
#[derive(Debug, Clone)]
pub struct TokenInterceptor(Option<AsciiMetadataValue>);

impl tonic::service::Interceptor for TokenInterceptor {
    fn call(
        &mut self,
        mut request: tonic::Request<()>,
    ) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(value) = &self.0 {
            request
                .metadata_mut()
                .insert("authorization", value.clone());
        }
        Ok(request)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("bad server address {0:?}: expected grpc://HOST:PORT")]
    Address(String),
    #[error("bad token: {0}")]
    Token(String),
    #[error("cannot connect to {address}: {source}")]
    Connect {
        address: String,
        source: tonic::transport::Error,
    },
}

/// `grpc://host:port` -> `http://host:port`.
pub fn endpoint_uri(address: &str) -> Result<String, ClientError> {
    let rest = address
        .strip_prefix("grpc://")
        .or_else(|| address.strip_prefix("http://"))
        .unwrap_or(address);
    if rest.is_empty() || rest.contains('/') || !rest.contains(':') {
        return Err(ClientError::Address(address.to_owned()));
    }
    Ok(format!("http://{rest}"))
}

/// Connects to `address`.
pub async fn connect(address: &str, token: Option<&str>) -> Result<Client, ClientError> {
    let uri = endpoint_uri(address)?;
    let endpoint =
        Endpoint::from_shared(uri).map_err(|_| ClientError::Address(address.to_owned()))?;
    let channel = endpoint
        .connect()
        .await
        .map_err(|source| ClientError::Connect {
            address: address.to_owned(),
            source,
        })?;
    let token = token
        .map(|t| {
            format!("Bearer {t}")
                .parse::<AsciiMetadataValue>()
                .map_err(|e| ClientError::Token(e.to_string()))
        })
        .transpose()?;
    Ok(
        BufferServerClient::with_interceptor(channel, TokenInterceptor(token))
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES),
    )
}

/// Whether a failed call is worth making again on a fresh connection: the server is gone
/// or going (a restart, a broken HTTP/2 session, a timeout), or it shed load. A refusal
/// that a retry cannot change (bad input, auth, an unknown call, a message over the size
/// limit, a missing resource) is not.
///
/// `ResourceExhausted` is retried: the buffer server never returns it itself, and tonic
/// returns it only for overload (the load-shed layer's "too many active requests", h2's
/// `ENHANCE_YOUR_CALM`) and for a decompression past the size limit, which this project
/// does not use (it sends nothing compressed). Overload passes; a message over the size
/// limit is `OutOfRange`, which is fatal. (The learner used to treat it as fatal and the
/// actors as retryable; one answer now holds for every role.)
pub fn retryable(status: &tonic::Status) -> bool {
    use tonic::Code;
    match status.code() {
        Code::Unavailable
        | Code::Unknown
        | Code::Cancelled
        | Code::Aborted
        | Code::DeadlineExceeded
        | Code::Internal
        | Code::ResourceExhausted => true,
        Code::Ok
        | Code::InvalidArgument
        | Code::FailedPrecondition
        | Code::Unauthenticated
        | Code::PermissionDenied
        | Code::Unimplemented
        | Code::OutOfRange
        | Code::NotFound
        | Code::AlreadyExists
        | Code::DataLoss => false,
    }
}

/// Reconnect delays: `initial`, doubled after every failed attempt, at most `max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    pub initial: Duration,
    pub max: Duration,
}

impl Default for Backoff {
    /// 100 ms doubling to 5 s: a restarted buffer server is back within a few seconds, and
    /// a role waiting for one should notice it soon after.
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(5),
        }
    }
}

impl Backoff {
    /// The delay after one that just failed.
    pub fn next(&self, delay: Duration) -> Duration {
        (delay * 2).min(self.max)
    }
}
