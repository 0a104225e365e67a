//! `headstart certs --out DIR [--hosts buffer-server,localhost,127.0.0.1] [--days N]
//! [--client]`: a private CA for one deployment and the certificates it signs, ECDSA P-256:
//!
//! - `ca.pem`, `ca-key.pem`: the CA (clients trust `ca.pem`: `--tls-ca`; the server too,
//!   for client certificates: `--tls-client-ca`);
//! - `server.pem`, `server-key.pem`: the buffer server's (`--tls-cert`, `--tls-key`), valid
//!   for every name of `--hosts` (DNS names and IP addresses);
//! - with `--client`: `client.pem`, `client-key.pem` (`--tls-client-cert`,
//!   `--tls-client-key`), for mutual TLS.
//!
//! Key files are created 0600. Existing files are never overwritten (a CA key replaced by
//! accident would orphan every certificate it signed). Prints one JSON line naming them.

use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use serde_json::json;

use super::bad_input;

#[derive(Args, Debug)]
pub struct CertsArgs {
    /// Folder to write the PEM files into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Names the server certificate is valid for, comma-separated: DNS names and IP
    /// addresses (a client checks the host of its --server address, or --tls-domain).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "buffer-server,localhost,127.0.0.1"
    )]
    pub hosts: Vec<String>,
    /// Days the certificates are valid from now.
    #[arg(long, default_value_t = 365)]
    pub days: u32,
    /// Also a client certificate (`client.pem`, `client-key.pem`) for mutual TLS.
    #[arg(long)]
    pub client: bool,
}

/// What [`generate`] wrote.
#[derive(Debug, Clone)]
pub struct Written {
    pub ca: PathBuf,
    pub ca_key: PathBuf,
    pub server: PathBuf,
    pub server_key: PathBuf,
    pub client: Option<(PathBuf, PathBuf)>,
}

pub fn run(args: CertsArgs) -> anyhow::Result<()> {
    let written = generate(&args.out, &args.hosts, args.days, args.client)?;
    println!(
        "{}",
        json!({
            "ca": written.ca.display().to_string(),
            "ca_key": written.ca_key.display().to_string(),
            "server": written.server.display().to_string(),
            "server_key": written.server_key.display().to_string(),
            "client": written.client.as_ref().map(|(c, _)| c.display().to_string()),
            "client_key": written.client.as_ref().map(|(_, k)| k.display().to_string()),
            "hosts": args.hosts,
            "days": args.days,
        })
    );
    Ok(())
}

/// Writes the CA, the server certificate for `hosts` and (`client`) a client certificate
/// into `out`, valid for `days` from now.
pub fn generate(out: &Path, hosts: &[String], days: u32, client: bool) -> anyhow::Result<Written> {
    let hosts: Vec<String> = hosts
        .iter()
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .collect();
    if hosts.is_empty() {
        return Err(bad_input(
            "--hosts: give at least one DNS name or IP address",
        ));
    }
    if days == 0 {
        return Err(bad_input("--days must be at least 1"));
    }
    let names = [
        "ca.pem",
        "ca-key.pem",
        "server.pem",
        "server-key.pem",
        "client.pem",
        "client-key.pem",
    ];
    let count = if client { 6 } else { 4 };
    for name in &names[..count] {
        let path = out.join(name);
        if path.exists() {
            return Err(bad_input(format!(
                "{} exists: certs never overwrites (remove it or pick another --out)",
                path.display()
            )));
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;

    let now = time::OffsetDateTime::now_utc();
    // A minute of slack for clocks a little behind this one.
    let not_before = now - time::Duration::minutes(1);
    let not_after = now + time::Duration::days(i64::from(days));

    let ca_key = KeyPair::generate().context("generating the CA key")?;
    let mut ca = CertificateParams::default();
    // A name of its own per CA (from its key): a client holding another deployment's CA is
    // then told "unknown issuer", not "bad signature" from the same-named other CA.
    let tag = hex::encode(&ca_key.public_key_raw()[1..7]);
    ca.distinguished_name
        .push(DnType::CommonName, format!("headstart deployment CA {tag}"));
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    ca.not_before = not_before;
    ca.not_after = not_after;
    let ca_cert = ca.self_signed(&ca_key).context("signing the CA")?;
    let ca_key_pem = ca_key.serialize_pem();
    let issuer = Issuer::new(ca, ca_key);

    let leaf = |common_name: &str, sans: Vec<String>, usage: ExtendedKeyUsagePurpose| {
        let key = KeyPair::generate()?;
        let mut params = CertificateParams::new(sans)?;
        params
            .distinguished_name
            .push(DnType::CommonName, common_name);
        params.is_ca = IsCa::ExplicitNoCa;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![usage];
        params.not_before = not_before;
        params.not_after = not_after;
        let cert = params.signed_by(&key, &issuer)?;
        Ok::<_, rcgen::Error>((cert.pem(), key.serialize_pem()))
    };
    // rcgen takes each name that parses as an IP address as an IP SAN, the rest as DNS.
    let (server_pem, server_key) = leaf(
        &hosts[0],
        hosts.clone(),
        ExtendedKeyUsagePurpose::ServerAuth,
    )
    .map_err(|e| bad_input(format!("--hosts {}: {e}", hosts.join(","))))?;

    let written = Written {
        ca: out.join("ca.pem"),
        ca_key: out.join("ca-key.pem"),
        server: out.join("server.pem"),
        server_key: out.join("server-key.pem"),
        client: client.then(|| (out.join("client.pem"), out.join("client-key.pem"))),
    };
    write(&written.ca, &ca_cert.pem(), false)?;
    write(&written.ca_key, &ca_key_pem, true)?;
    write(&written.server, &server_pem, false)?;
    write(&written.server_key, &server_key, true)?;
    if let Some((cert, key)) = &written.client {
        let (client_pem, client_key) = leaf(
            "headstart client",
            vec!["headstart-client".to_owned()],
            ExtendedKeyUsagePurpose::ClientAuth,
        )
        .context("signing the client certificate")?;
        write(cert, &client_pem, false)?;
        write(key, &client_key, true)?;
    }
    Ok(written)
}

/// Creates `path` (never replacing a file), 0600 when it holds a `secret` key.
fn write(path: &Path, text: &str, secret: bool) -> anyhow::Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(if secret { 0o600 } else { 0o644 })
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    file.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}
