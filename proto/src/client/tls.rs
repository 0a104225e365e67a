//! The client's TLS settings and what a failed TLS connection means.

use tonic::transport::{Certificate, ClientTlsConfig, Identity};

use super::ClientError;

/// What a TLS client trusts and presents; every field optional.
#[derive(Clone, Default, PartialEq, Eq)]
pub struct ClientTls {
    /// PEM certificates of the CA(s) the server's certificate must chain to. None: the
    /// system's roots (a server with a certificate of a public CA).
    pub ca_pem: Option<Vec<u8>>,
    /// The name the server's certificate must hold. None: the address's host.
    pub domain: Option<String>,
    /// PEM certificate chain and private key this client presents (mutual TLS).
    pub identity: Option<(Vec<u8>, Vec<u8>)>,
}

/// Never the key: configs get logged.
impl std::fmt::Debug for ClientTls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClientTls")
            .field("ca_pem_bytes", &self.ca_pem.as_ref().map(Vec::len))
            .field("domain", &self.domain)
            .field("identity", &self.identity.is_some())
            .finish()
    }
}

impl ClientTls {
    pub(super) fn config(&self) -> ClientTlsConfig {
        let config = ClientTlsConfig::new();
        // A given CA replaces the system's roots: a private CA pins the server to it.
        let mut config = match &self.ca_pem {
            Some(pem) => config.ca_certificate(Certificate::from_pem(pem)),
            None => config.with_native_roots(),
        };
        if let Some(domain) = &self.domain {
            config = config.domain_name(domain.clone());
        }
        if let Some((cert, key)) = &self.identity {
            config = config.identity(Identity::from_pem(cert, key));
        }
        config
    }
}

/// `error` and its causes, `: `-separated (tonic's own message is only "transport error").
pub(super) fn causes(error: &(dyn std::error::Error + 'static)) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut next = Some(error);
    while let Some(cause) = next {
        let text = cause.to_string();
        // An io::Error shows its inner error's text and then yields that error's source.
        if !parts.iter().any(|p| p.contains(&text)) {
            parts.push(text);
        }
        next = cause.source();
    }
    // tonic's own "transport error" says nothing once a cause follows.
    if parts.len() > 1 && parts[0] == "transport error" {
        parts.remove(0);
    }
    parts.join(": ")
}

/// A failed connect as an error: an untrusted certificate (rustls says "invalid peer
/// certificate": an unknown issuer, a name it does not hold, an expired one) is not
/// retryable, anything else is.
pub(super) fn connect_error(address: &str, error: &tonic::transport::Error) -> ClientError {
    let reason = causes(error);
    let address = address.to_owned();
    if reason.contains("invalid peer certificate") {
        ClientError::Untrusted { address, reason }
    } else {
        ClientError::Connect { address, reason }
    }
}
