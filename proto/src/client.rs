//! Connecting to a buffer server (the one client every role uses): `grpc://host:port` (or `host:port`, `http://host:port`)
//! with the 64 MiB message limits on both directions, and an optional bearer token.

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
