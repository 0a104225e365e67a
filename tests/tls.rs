//! TLS between real processes: `headstart certs` makes a CA and the certificates it signs;
//! a buffer server with `--tls-cert/--tls-key` serves only TLS, which `status` and
//! `demos submit` speak with `--tls-ca` (or `HEADSTART_TLS_CA`); a client trusting another
//! CA, checking another name, or speaking plain text is refused; with `--tls-client-ca` a
//! client without a certificate is too; and a service-mode `headstart train` run over TLS
//! (its own certificates, or `--tls auto`) reaches its end, so learner and actors spoke it.

mod common;

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::roles::{Proc, server_with};
use common::{EXE, Train, scratch, workspace};
use serde_json::Value;

fn headstart(args: &[&str]) -> Output {
    Command::new(EXE).args(args).output().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `headstart certs --out DIR EXTRA...`, checked: every file it names exists, keys 0600.
fn certs(dir: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["certs", "--out", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    let out = headstart(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let written: Value = serde_json::from_slice(&out.stdout).unwrap();
    for (field, mode) in [
        ("ca", 0o644),
        ("ca_key", 0o600),
        ("server", 0o644),
        ("server_key", 0o600),
    ] {
        let path = PathBuf::from(written[field].as_str().unwrap());
        let meta = std::fs::metadata(&path).unwrap();
        // The umask may take bits away from 0644, never add any to 0600.
        assert_eq!(meta.permissions().mode() & 0o777 & !mode, 0, "{field}");
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("-----BEGIN "), "{field}: {text}");
    }
    written
}

fn path(written: &Value, field: &str) -> String {
    written[field].as_str().unwrap().to_owned()
}

/// A TLS buffer server with `extra` flags; its `grpcs://` address.
fn tls_server(dir: &Path, written: &Value, extra: &[&str]) -> (Proc, String) {
    let (cert, key) = (path(written, "server"), path(written, "server_key"));
    let mut args = vec!["--tls-cert", cert.as_str(), "--tls-key", key.as_str()];
    args.extend_from_slice(extra);
    let (server, grpc) = server_with(dir, "127.0.0.1:0", &args);
    assert!(grpc.starts_with("grpcs://127.0.0.1:"), "{grpc}");
    (server, grpc)
}

fn status(server: &str, extra: &[&str]) -> Output {
    let mut args = vec!["status", "--server", server, "--json"];
    args.extend_from_slice(extra);
    headstart(&args)
}

#[test]
fn clients_trusting_the_ca_connect_and_the_rest_are_refused() {
    let dir = scratch("tls");
    let written = certs(&dir.join("certs"), &[]);
    assert!(written["client"].is_null());
    // certs never overwrites a CA.
    let again = headstart(&["certs", "--out", dir.join("certs").to_str().unwrap()]);
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));
    assert!(stderr(&again).contains("exists"), "{}", stderr(&again));
    let other = certs(&dir.join("other"), &[]);
    let (ca, other_ca) = (path(&written, "ca"), path(&other, "ca"));
    let (_server, grpcs) = tls_server(&dir, &written, &[]);
    let plain = grpcs.replace("grpcs://", "grpc://");

    let trusted = status(&grpcs, &["--tls-ca", &ca]);
    assert!(trusted.status.success(), "{}", stderr(&trusted));
    // A CA turns TLS on whatever the scheme; so does HEADSTART_TLS_CA.
    let by_ca = status(&plain, &["--tls-ca", &ca]);
    assert!(by_ca.status.success(), "{}", stderr(&by_ca));
    let by_env = Command::new(EXE)
        .args(["status", "--server", &plain, "--json"])
        .env("HEADSTART_TLS_CA", &ca)
        .output()
        .unwrap();
    assert!(by_env.status.success(), "{}", stderr(&by_env));

    // Another CA, or a name the certificate does not hold: not trusted, and said so.
    for extra in [
        &["--tls-ca", other_ca.as_str()][..],
        &["--tls-ca", ca.as_str(), "--tls-domain", "elsewhere.example"][..],
    ] {
        let refused = status(&grpcs, extra);
        let text = stderr(&refused);
        assert!(!refused.status.success(), "{extra:?}: {text}");
        assert!(text.contains(&grpcs), "{extra:?}: {text}");
        assert!(text.contains("not trusted"), "{extra:?}: {text}");
    }
    // Plain text against a TLS-only server gets no answer.
    let plaintext = status(&plain, &[]);
    assert!(!plaintext.status.success(), "{}", stderr(&plaintext));
    // A file that is not PEM is bad input naming the flag.
    let bogus = dir.join("bogus.pem");
    std::fs::write(&bogus, "not a certificate\n").unwrap();
    let bad = status(&grpcs, &["--tls-ca", bogus.to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
    assert!(stderr(&bad).contains("--tls-ca"), "{}", stderr(&bad));

    // The bot dataset goes in over TLS, and the table says so over TLS.
    let dataset = workspace().join("data/O1Dlhb_bot.safetensors");
    let submitted = headstart(&[
        "demos",
        "submit",
        dataset.to_str().unwrap(),
        "--server",
        &grpcs,
        "--tls-ca",
        &ca,
    ]);
    assert!(submitted.status.success(), "{}", stderr(&submitted));
    let stats = headstart(&[
        "demos", "stats", "--server", &grpcs, "--tls-ca", &ca, "--json",
    ]);
    assert!(stats.status.success(), "{}", stderr(&stats));
    let stats: Value = serde_json::from_slice(&stats.stdout).unwrap();
    assert_eq!(stats["episodes"], 64, "{stats}");
}

#[test]
fn mutual_tls_refuses_a_client_without_a_certificate() {
    let dir = scratch("mtls");
    let written = certs(&dir.join("certs"), &["--client"]);
    let ca = path(&written, "ca");
    let (cert, key) = (path(&written, "client"), path(&written, "client_key"));
    assert_eq!(
        std::fs::metadata(&key).unwrap().permissions().mode() & 0o077,
        0
    );
    let (_server, grpcs) = tls_server(&dir, &written, &["--tls-client-ca", &ca]);
    let anonymous = status(&grpcs, &["--tls-ca", &ca]);
    assert!(!anonymous.status.success(), "{}", stderr(&anonymous));
    let half = status(&grpcs, &["--tls-ca", &ca, "--tls-client-cert", &cert]);
    assert_eq!(half.status.code(), Some(2), "{}", stderr(&half));
    let known = status(
        &grpcs,
        &[
            "--tls-ca",
            &ca,
            "--tls-client-cert",
            &cert,
            "--tls-client-key",
            &key,
        ],
    );
    assert!(known.status.success(), "{}", stderr(&known));
}

#[test]
fn plan_carries_the_client_flags_and_their_variables() {
    let plan = |extra: &[&str], env: &[(&str, &str)]| {
        let out = Command::new(EXE)
            .args(["plan", "--role", "learner"])
            .args(extra)
            .envs(env.iter().copied())
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        String::from_utf8(out.stdout).unwrap()
    };
    let dir = scratch("plan");
    let written = certs(&dir.join("certs"), &[]);
    let ca = path(&written, "ca");
    let by_flag = plan(&["--tls-ca", &ca, "--tls-domain", "buffer-server"], &[]);
    assert!(by_flag.contains(&format!("--tls-ca\n{ca}\n")), "{by_flag}");
    assert!(
        by_flag.contains("--tls-domain\nbuffer-server\n"),
        "{by_flag}"
    );
    let by_env = plan(&[], &[("HEADSTART_TLS_CA", &ca)]);
    assert!(by_env.contains(&format!("--tls-ca\n{ca}\n")), "{by_env}");
    // An empty variable (compose's `${VAR:-}`) is no TLS.
    let empty = plan(&[], &[("HEADSTART_TLS_CA", "")]);
    assert!(!empty.contains("--tls"), "{empty}");
}

/// DoorKey-5x5, PPO only, 2 actors x 2 envs, 256 frames per update, 1024 frames.
fn write_config(dir: &Path) -> PathBuf {
    let path = dir.join("run.toml");
    std::fs::write(
        &path,
        r#"name = "tls-test"
reproduces = "test"
[env]
task = "DoorKey-5x5"
train_levels = { start = 0, count = 100 }
[learner]
steps_per_update = 256
total_frames = 1024
ppo = "minigrid"
[actors]
count = 2
envs = 2
"#,
    )
    .unwrap();
    path
}

/// A service run over TLS to its end: the server it started said `grpcs://`.
fn run_to_the_end(config: &Path, run_dir: &Path, tls: &[&str]) {
    let mut args = vec![
        config.to_str().unwrap(),
        "--run-dir",
        run_dir.to_str().unwrap(),
    ];
    args.extend_from_slice(tls);
    let mut train = Train::spawn(&args);
    let server = train.until("spawned");
    assert_eq!(server["role"], "buffer-server");
    assert!(
        server["grpc"].as_str().unwrap().starts_with("grpcs://"),
        "{server}"
    );
    let stopped = train.until("stopped");
    assert_eq!(stopped["reason"], "total_frames", "{stopped}");
    assert_eq!(stopped["frames"], 1024);
    assert!(train.child.wait().unwrap().success());
}

#[test]
fn a_service_run_over_tls_reaches_total_frames() {
    let dir = scratch("train");
    let config = write_config(&dir);
    let written = certs(&dir.join("certs"), &["--hosts", "localhost,127.0.0.1"]);
    let (cert, key, ca) = (
        path(&written, "server"),
        path(&written, "server_key"),
        path(&written, "ca"),
    );
    run_to_the_end(
        &config,
        &dir.join("run"),
        &["--tls-cert", &cert, "--tls-key", &key, "--tls-ca", &ca],
    );
    let auto_dir = dir.join("auto");
    run_to_the_end(&config, &auto_dir, &["--tls", "auto"]);
    assert!(auto_dir.join("tls/ca.pem").exists());
    // Client flags without a TLS server to use them on are bad input.
    let lonely_dir = dir.join("lonely");
    let lonely = headstart(&[
        "train",
        config.to_str().unwrap(),
        "--run-dir",
        lonely_dir.to_str().unwrap(),
        "--tls-ca",
        &ca,
    ]);
    assert_eq!(lonely.status.code(), Some(2), "{}", stderr(&lonely));
}
