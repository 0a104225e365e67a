//! `grpc://host:port` and `shm://<name>` addresses.

use std::fmt;
use std::str::FromStr;

use crate::TransportError;

/// Where a subscriber lives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    /// `host:port` of a tonic server.
    Grpc(String),
    /// Name of an iceoryx2 channel on this host (`[A-Za-z0-9_-]`, at most 64 bytes).
    Shm(String),
}

impl FromStr for Address {
    type Err = TransportError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = |reason: &str| TransportError::BadAddress {
            address: text.to_string(),
            reason: reason.to_string(),
        };
        if let Some(endpoint) = text.strip_prefix("grpc://") {
            let (host, port) = endpoint
                .rsplit_once(':')
                .ok_or_else(|| bad("expected grpc://host:port"))?;
            if host.is_empty() {
                return Err(bad("empty host"));
            }
            port.parse::<u16>()
                .map_err(|_| bad("port is not a number in 0..65535"))?;
            Ok(Self::Grpc(endpoint.to_string()))
        } else if let Some(name) = text.strip_prefix("shm://") {
            validate_shm_name(name).map_err(|reason| bad(&reason))?;
            Ok(Self::Shm(name.to_string()))
        } else {
            Err(bad("expected grpc://host:port or shm://<name>"))
        }
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Grpc(endpoint) => write!(f, "grpc://{endpoint}"),
            Self::Shm(name) => write!(f, "shm://{name}"),
        }
    }
}

/// Shared-memory names become file names and iceoryx2 service names: keep them plain.
pub(crate) fn validate_shm_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 64 {
        return Err(format!("shm name must be 1..=64 bytes, got {}", name.len()));
    }
    if let Some(bad) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(format!(
            "shm name may only hold [A-Za-z0-9_-], found {bad:?}"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_both_schemes_and_rejects_the_rest() {
        assert_eq!(
            "grpc://127.0.0.1:50051".parse::<Address>().unwrap(),
            Address::Grpc("127.0.0.1:50051".into())
        );
        assert_eq!(
            "shm://run-1".parse::<Address>().unwrap(),
            Address::Shm("run-1".into())
        );
        for bad in [
            "tcp://x:1",
            "grpc://nohost",
            "grpc://:1",
            "grpc://h:99999",
            "shm://",
            "shm://a/b",
            "shm://a b",
        ] {
            let error = bad.parse::<Address>().unwrap_err().to_string();
            assert!(error.contains(bad), "{error}");
        }
    }
}
