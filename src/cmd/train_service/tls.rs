//! TLS between the roles of a service-mode run: the buffer server's identity and what the
//! clients trust, given as flags (or `HEADSTART_TLS_*`), or `--tls auto`: a fresh CA and a
//! server certificate for the loopback names in the run dir's `tls/`, made for this run
//! (`headstart certs` writes the same files).
//!
//! The roles get TLS as flags on their command lines only: the supervisor removes the
//! `HEADSTART_TLS_*` variables from their environment, so variables meant for another
//! deployment never turn TLS on against this run's own server.

use std::path::Path;

use anyhow::Context;
use clap::ValueEnum;

use crate::cmd::{ServerTlsArgs, TlsArgs, bad_input};

/// Every variable the TLS flags read.
pub const VARIABLES: [&str; 7] = [
    "HEADSTART_TLS_CERT",
    "HEADSTART_TLS_KEY",
    "HEADSTART_TLS_CLIENT_CA",
    "HEADSTART_TLS_CA",
    "HEADSTART_TLS_DOMAIN",
    "HEADSTART_TLS_CLIENT_CERT",
    "HEADSTART_TLS_CLIENT_KEY",
];

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TlsMode {
    /// A CA and server certificate made for this run in `<run dir>/tls/`.
    Auto,
}

#[derive(clap::Args, Debug, Clone, Default)]
pub struct ServiceTlsArgs {
    /// Service mode: TLS between the roles with certificates made for this run in
    /// `<run dir>/tls/` (instead of --tls-cert/--tls-key/--tls-ca).
    #[arg(long, value_enum, value_name = "auto")]
    pub tls: Option<TlsMode>,
    #[command(flatten)]
    pub server: ServerTlsArgs,
    #[command(flatten)]
    pub client: TlsArgs,
}

/// The TLS flags of the buffer server's command line and of every client role's.
#[derive(Debug, Clone, Default)]
pub struct Planned {
    pub server: Vec<String>,
    pub client: Vec<String>,
}

impl ServiceTlsArgs {
    /// The roles' TLS flags; `--tls auto` writes its certificates into `run_dir` first.
    pub fn plan(&self, run_dir: &Path) -> anyhow::Result<Planned> {
        let server = self.server.to_args();
        let client = self.client.to_args();
        if self.tls == Some(TlsMode::Auto) {
            if !server.is_empty() || !client.is_empty() {
                return Err(bad_input(
                    "--tls auto makes its own certificates: drop the other --tls-* flags \
                     (and HEADSTART_TLS_* variables)",
                ));
            }
            return auto(run_dir);
        }
        if server.is_empty() && !client.is_empty() {
            return Err(bad_input(format!(
                "{} (from flags or HEADSTART_TLS_* variables): this run's buffer server serves \
                 TLS only with --tls-cert and --tls-key (or --tls auto)",
                client
                    .iter()
                    .filter(|a| a.starts_with("--"))
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(" ")
            )));
        }
        // Checked here, not by the first role that reads them.
        self.server.resolve()?;
        self.client.resolve()?;
        Ok(Planned { server, client })
    }
}

fn auto(run_dir: &Path) -> anyhow::Result<Planned> {
    let dir = run_dir.join("tls");
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    let hosts = ["localhost".to_owned(), "127.0.0.1".to_owned()];
    let written = crate::cmd::certs::generate(&dir, &hosts, 30, false)?;
    let path = |p: &Path| p.display().to_string();
    Ok(Planned {
        server: vec![
            "--tls-cert".into(),
            path(&written.server),
            "--tls-key".into(),
            path(&written.server_key),
        ],
        client: vec!["--tls-ca".into(), path(&written.ca)],
    })
}
