//! The buffer-server client (`headstart_proto::client`), with its errors in the actor's terms.

pub use headstart_proto::client::Client;
use headstart_proto::client::{self, ClientError};

use crate::error::ActorError;

impl From<ClientError> for ActorError {
    fn from(error: ClientError) -> Self {
        match error {
            ClientError::Address(address) => ActorError::Address(address),
            ClientError::Token(reason) => ActorError::Config(format!("token: {reason}")),
            ClientError::Connect { address, source } => ActorError::Connect {
                address,
                message: source.to_string(),
            },
        }
    }
}

/// `grpc://host:port` (or `http://host:port`, `host:port`) -> `http://host:port`.
pub fn endpoint_uri(address: &str) -> Result<String, ActorError> {
    Ok(client::endpoint_uri(address)?)
}

/// Connects to the buffer server at `address`.
pub async fn connect(address: &str, token: Option<&str>) -> Result<Client, ActorError> {
    Ok(client::connect(address, token).await?)
}
