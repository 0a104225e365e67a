//! The buffer-server client (`headstart_proto::client`), with its errors in the actor's terms.

pub use headstart_proto::client::Client;
use headstart_proto::client::{self, ClientError, ClientOptions};

use crate::error::ActorError;

impl From<ClientError> for ActorError {
    fn from(error: ClientError) -> Self {
        match error {
            ClientError::Address(address) => ActorError::Address(address),
            ClientError::Token(reason) => ActorError::Config(format!("token: {reason}")),
            // A certificate the actor does not trust, or TLS files that do not parse, stay
            // so however often it reconnects: its settings are wrong.
            error @ (ClientError::Tls { .. } | ClientError::Untrusted { .. }) => {
                ActorError::Config(error.to_string())
            }
            ClientError::Connect { address, reason } => ActorError::Connect {
                address,
                message: reason,
            },
        }
    }
}

/// `grpc://host:port` (or `http://host:port`, `host:port`) -> `http://host:port`;
/// `grpcs://host:port` -> `https://host:port`.
pub fn endpoint_uri(address: &str) -> Result<String, ActorError> {
    Ok(client::endpoint_uri(address)?)
}

/// Connects to the buffer server at `address`.
pub async fn connect(address: &str, options: &ClientOptions) -> Result<Client, ActorError> {
    Ok(client::connect(address, options).await?)
}
