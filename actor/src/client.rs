//! Connecting to the buffer server over gRPC with headstart's message limits on both
//! directions and an optional bearer token.

use headstart_proto::MAX_MESSAGE_BYTES;
use headstart_proto::v1::buffer_server_client::BufferServerClient;
use tonic::metadata::AsciiMetadataValue;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

use crate::error::ActorError;

/// A client whose calls carry the token (when there is one).
pub type Client = BufferServerClient<InterceptedService<Channel, BearerToken>>;

/// Adds `authorization: Bearer <token>` to every call.
#[derive(Debug, Clone)]
pub struct BearerToken(Option<AsciiMetadataValue>);

impl tonic::service::Interceptor for BearerToken {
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

/// `grpc://host:port` (or `http://host:port`, `host:port`) -> `http://host:port`.
pub fn endpoint_uri(address: &str) -> Result<String, ActorError> {
    let rest = address
        .strip_prefix("grpc://")
        .or_else(|| address.strip_prefix("http://"))
        .unwrap_or(address);
    if rest.is_empty() || rest.contains('/') || !rest.contains(':') {
        return Err(ActorError::Address(address.to_owned()));
    }
    Ok(format!("http://{rest}"))
}

/// Connects to the buffer server at `address`.
pub async fn connect(address: &str, token: Option<&str>) -> Result<Client, ActorError> {
    let uri = endpoint_uri(address)?;
    let endpoint =
        Endpoint::from_shared(uri).map_err(|_| ActorError::Address(address.to_owned()))?;
    let channel = endpoint.connect().await.map_err(|e| ActorError::Connect {
        address: address.to_owned(),
        message: e.to_string(),
    })?;
    let token = token
        .map(|t| format!("Bearer {t}").parse::<AsciiMetadataValue>())
        .transpose()
        .map_err(|e| ActorError::Config(format!("token: {e}")))?;
    Ok(
        BufferServerClient::with_interceptor(channel, BearerToken(token))
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES),
    )
}
