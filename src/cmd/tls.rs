//! The TLS flags: a client's ([`TlsArgs`], flattened into every role and command that
//! connects to a buffer server, beside `TokenArgs`) and the buffer server's
//! ([`ServerTlsArgs`]). Each has an environment variable so a container can set it; an
//! empty variable counts as unset (compose passes `${VAR:-}` through as empty).
//!
//! The names keep the two sides apart, so one environment (`headstart train`, a host with
//! every role) can hold both: the server reads `HEADSTART_TLS_CERT`, `HEADSTART_TLS_KEY` and
//! `HEADSTART_TLS_CLIENT_CA`; a client `HEADSTART_TLS_CA`, `HEADSTART_TLS_DOMAIN`,
//! `HEADSTART_TLS_CLIENT_CERT` and `HEADSTART_TLS_CLIENT_KEY`.

use std::path::{Path, PathBuf};

use headstart_buffer_server::server::ServerTls;
use headstart_proto::client::{ClientOptions, ClientTls};

use super::{TokenArgs, bad_input};

/// A path flag that takes an empty value (from an empty variable) as "not given".
fn path(text: &str) -> Result<PathBuf, std::convert::Infallible> {
    Ok(PathBuf::from(text))
}

fn given(path: &Option<PathBuf>) -> Option<&Path> {
    path.as_deref().filter(|p| !p.as_os_str().is_empty())
}

/// How a client speaks TLS to the buffer server. With any of these set (or a
/// `grpcs://HOST:PORT` server address, which means the system's roots), it does.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct TlsArgs {
    /// Speak TLS and trust this CA's certificates (PEM) for the server's, instead of the
    /// system's roots.
    #[arg(long, env = "HEADSTART_TLS_CA", value_name = "PEM", value_parser = path)]
    pub tls_ca: Option<PathBuf>,
    /// The name the server's certificate must hold (default: the server address's host).
    #[arg(long, env = "HEADSTART_TLS_DOMAIN", value_name = "NAME")]
    pub tls_domain: Option<String>,
    /// Mutual TLS: the certificate (PEM) this client presents; with --tls-client-key.
    #[arg(long, env = "HEADSTART_TLS_CLIENT_CERT", value_name = "PEM", value_parser = path)]
    pub tls_client_cert: Option<PathBuf>,
    /// Mutual TLS: the private key (PEM) of --tls-client-cert.
    #[arg(long, env = "HEADSTART_TLS_CLIENT_KEY", value_name = "PEM", value_parser = path)]
    pub tls_client_key: Option<PathBuf>,
}

impl TlsArgs {
    /// The client's TLS settings with their files read; None when no flag is given.
    pub fn resolve(&self) -> anyhow::Result<Option<ClientTls>> {
        let ca = given(&self.tls_ca);
        let domain = self.tls_domain.clone().filter(|d| !d.is_empty());
        let identity = match (given(&self.tls_client_cert), given(&self.tls_client_key)) {
            (Some(cert), Some(key)) => Some((
                read_pem("--tls-client-cert", cert, Pem::Certificate)?,
                read_pem("--tls-client-key", key, Pem::Key)?,
            )),
            (None, None) => None,
            _ => {
                return Err(bad_input(
                    "--tls-client-cert and --tls-client-key go together",
                ));
            }
        };
        if ca.is_none() && domain.is_none() && identity.is_none() {
            return Ok(None);
        }
        Ok(Some(ClientTls {
            ca_pem: ca
                .map(|p| read_pem("--tls-ca", p, Pem::Certificate))
                .transpose()?,
            domain,
            identity,
        }))
    }

    /// The token and TLS settings a role connects with.
    pub fn options(&self, token: &TokenArgs) -> anyhow::Result<ClientOptions> {
        Ok(ClientOptions {
            token: token.resolve()?,
            tls: self.resolve()?,
        })
    }

    /// These flags on a planned role's command line.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        for (flag, value) in [
            (
                "--tls-ca",
                given(&self.tls_ca).map(|p| p.display().to_string()),
            ),
            (
                "--tls-domain",
                self.tls_domain.clone().filter(|d| !d.is_empty()),
            ),
            (
                "--tls-client-cert",
                given(&self.tls_client_cert).map(|p| p.display().to_string()),
            ),
            (
                "--tls-client-key",
                given(&self.tls_client_key).map(|p| p.display().to_string()),
            ),
        ] {
            if let Some(value) = value {
                args.extend([flag.to_owned(), value]);
            }
        }
        args
    }
}

/// The buffer server's TLS identity. With it the server serves only TLS.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ServerTlsArgs {
    /// Serve TLS only, with this certificate chain (PEM); with --tls-key.
    #[arg(long, env = "HEADSTART_TLS_CERT", value_name = "PEM", value_parser = path)]
    pub tls_cert: Option<PathBuf>,
    /// The private key (PEM) of --tls-cert.
    #[arg(long, env = "HEADSTART_TLS_KEY", value_name = "PEM", value_parser = path)]
    pub tls_key: Option<PathBuf>,
    /// Mutual TLS: refuse every client without a certificate signed by this CA (PEM).
    #[arg(long, env = "HEADSTART_TLS_CLIENT_CA", value_name = "PEM", value_parser = path)]
    pub tls_client_ca: Option<PathBuf>,
}

impl ServerTlsArgs {
    /// The server's TLS identity with its files read; None when no flag is given.
    pub fn resolve(&self) -> anyhow::Result<Option<ServerTls>> {
        let client_ca = given(&self.tls_client_ca);
        let (cert, key) = match (given(&self.tls_cert), given(&self.tls_key)) {
            (Some(cert), Some(key)) => (cert, key),
            (None, None) if client_ca.is_none() => return Ok(None),
            (None, None) => {
                return Err(bad_input("--tls-client-ca needs --tls-cert and --tls-key"));
            }
            _ => return Err(bad_input("--tls-cert and --tls-key go together")),
        };
        Ok(Some(ServerTls {
            cert_pem: read_pem("--tls-cert", cert, Pem::Certificate)?,
            key_pem: read_pem("--tls-key", key, Pem::Key)?,
            client_ca_pem: client_ca
                .map(|p| read_pem("--tls-client-ca", p, Pem::Certificate))
                .transpose()?,
        }))
    }

    /// These flags on a planned buffer server's command line.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        for (flag, value) in [
            ("--tls-cert", given(&self.tls_cert)),
            ("--tls-key", given(&self.tls_key)),
            ("--tls-client-ca", given(&self.tls_client_ca)),
        ] {
            if let Some(value) = value {
                args.extend([flag.to_owned(), value.display().to_string()]);
            }
        }
        args
    }
}

#[derive(Clone, Copy)]
enum Pem {
    Certificate,
    Key,
}

/// The file of `flag`, which must hold a PEM block of `kind` (a file of another format would
/// otherwise surface only as a failed handshake).
fn read_pem(flag: &str, path: &Path, kind: Pem) -> anyhow::Result<Vec<u8>> {
    let bytes =
        std::fs::read(path).map_err(|e| bad_input(format!("{flag} {}: {e}", path.display())))?;
    let text = String::from_utf8_lossy(&bytes);
    let (marker, what) = match kind {
        Pem::Certificate => ("-----BEGIN CERTIFICATE-----", "a PEM certificate"),
        Pem::Key => ("PRIVATE KEY-----", "a PEM private key"),
    };
    if !text.contains(marker) {
        return Err(bad_input(format!(
            "{flag} {}: the file holds no {what}",
            path.display()
        )));
    }
    Ok(bytes)
}
