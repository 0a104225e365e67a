//! Connecting to a buffer server (the one client every role uses): `grpc://host:port` (or
//! `host:port`, `http://host:port`) in plain text, `grpcs://host:port` (or `https://`) over
//! TLS, with the 64 MiB message limits on both directions and an optional bearer token
//! ([`ClientOptions`]); which failed calls are worth retrying ([`retryable`]) and how long
//! to wait between attempts ([`Backoff`]).
//!
//! TLS is on when the address says `grpcs://` or when [`ClientOptions::tls`] is set (a
//! `grpc://` address with a CA given still speaks TLS: the CA is only there for it). The
//! server's certificate must chain to the given CA, else to the system's roots, and be valid
//! for [`ClientTls::domain`], else for the address's host (a DNS name or an IP address).

mod tls;

use std::time::Duration;

use crate::MAX_MESSAGE_BYTES;
use crate::v1::buffer_server_client::BufferServerClient;
pub use tls::ClientTls;
use tonic::metadata::AsciiMetadataValue;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

/// A client whose calls carry the token (when one is given).
pub type Client = BufferServerClient<InterceptedService<Channel, TokenInterceptor>>;

/// How a role connects: its token and its TLS settings (both optional).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ClientOptions {
    /// Sent as `authorization: Bearer <token>` on every call.
    pub token: Option<String>,
    /// With it the client speaks TLS whatever the address's scheme.
    pub tls: Option<ClientTls>,
}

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
    #[error("bad server address {0:?}: expected grpc://HOST:PORT or grpcs://HOST:PORT")]
    Address(String),
    #[error("bad token: {0}")]
    Token(String),
    /// The TLS settings cannot be used (a CA, certificate or key that does not parse).
    #[error("TLS settings for {address}: {reason}")]
    Tls { address: String, reason: String },
    /// The server's certificate does not chain to a trusted CA or is not valid for the
    /// name checked: retrying cannot help.
    #[error(
        "cannot connect to {address}: the server's TLS certificate is not trusted ({reason}); \
         check --tls-ca (the CA that signed it) and --tls-domain (a name it holds)"
    )]
    Untrusted { address: String, reason: String },
    /// The server is not there (or not yet): worth retrying.
    #[error("cannot connect to {address}: {reason}")]
    Connect { address: String, reason: String },
}

/// Whether `address` asks for TLS by its scheme (`grpcs://`, `https://`).
pub fn tls_scheme(address: &str) -> bool {
    address.starts_with("grpcs://") || address.starts_with("https://")
}

/// `grpc://host:port` -> `http://host:port`; `grpcs://host:port` -> `https://host:port`.
pub fn endpoint_uri(address: &str) -> Result<String, ClientError> {
    let rest = ["grpc://", "http://", "grpcs://", "https://"]
        .iter()
        .find_map(|scheme| address.strip_prefix(scheme))
        .unwrap_or(address);
    if rest.is_empty() || rest.contains('/') || !rest.contains(':') {
        return Err(ClientError::Address(address.to_owned()));
    }
    let scheme = if tls_scheme(address) { "https" } else { "http" };
    Ok(format!("{scheme}://{rest}"))
}

/// How long a dial may take before `connect` fails.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
/// How often an HTTP/2 ping goes out on a connection.
pub const KEEP_ALIVE_INTERVAL: Duration = Duration::from_secs(10);
/// How long a ping may go unanswered before the connection counts as dead.
pub const KEEP_ALIVE_TIMEOUT: Duration = Duration::from_secs(20);

/// Connects to `address`.
pub async fn connect(address: &str, options: &ClientOptions) -> Result<Client, ClientError> {
    let mut uri = endpoint_uri(address)?;
    let tls = match &options.tls {
        Some(tls) => Some(tls.clone()),
        None if tls_scheme(address) => Some(ClientTls::default()),
        None => None,
    };
    if tls.is_some() && !tls_scheme(address) {
        uri = uri.replacen("http://", "https://", 1);
    }
    // HTTP/2 pings on every connection, idle or not: a link that dies silently (a cut
    // network, a peer that moved address) fails the connection within
    // KEEP_ALIVE_INTERVAL + KEEP_ALIVE_TIMEOUT, so the caller's reconnect starts then,
    // not when TCP gives up after minutes. A bounded connect does the same for a dial.
    let mut endpoint = Endpoint::from_shared(uri)
        .map_err(|_| ClientError::Address(address.to_owned()))?
        .connect_timeout(CONNECT_TIMEOUT)
        .http2_keep_alive_interval(KEEP_ALIVE_INTERVAL)
        .keep_alive_timeout(KEEP_ALIVE_TIMEOUT)
        .keep_alive_while_idle(true);
    if let Some(tls) = &tls {
        endpoint = endpoint
            .tls_config(tls.config())
            .map_err(|e| ClientError::Tls {
                address: address.to_owned(),
                reason: tls::causes(&e),
            })?;
    }
    let channel = endpoint
        .connect()
        .await
        .map_err(|e| tls::connect_error(address, &e))?;
    let token = options
        .token
        .as_deref()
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
