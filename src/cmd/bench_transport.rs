//! `headstart bench transport`, and the publisher/subscriber peers it (and the transport
//! test suite in `tests/transport.rs`) runs as separate processes.
//!
//! Peers report on stdout as JSON lines: the subscriber first prints
//! `{"event":"ready","address":..}`, both print `{"event":"done",..}` at the end, and a
//! reconnecting publisher prints `{"event":"error",..}` for each failure it survives.

mod publish;
mod subscribe;

use std::io::Write;

use anyhow::Context;
use clap::{Args, Subcommand};
use headstart_transport::Address;
use headstart_transport::probe::{PeerProcess, Sizes};
use serde_json::json;

use super::bad_input;
use publish::{PublishArgs, publish};
use subscribe::{SubscribeArgs, subscribe};

#[derive(Args)]
pub struct TransportBenchArgs {
    /// Bytes per message.
    #[arg(long, default_value_t = 65536)]
    payload: usize,
    /// Messages to send over each transport.
    #[arg(long, default_value_t = 20000)]
    messages: u64,
    /// Print the JSON line only (the default prints it too; kept for symmetry with other benches).
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
pub enum PeerCommand {
    /// Receive and check messages, then print a summary.
    Subscribe(SubscribeArgs),
    /// Send deterministic messages.
    Publish(PublishArgs),
}

pub fn peer(command: PeerCommand) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    match command {
        PeerCommand::Subscribe(args) => runtime.block_on(subscribe(args)),
        PeerCommand::Publish(args) => runtime.block_on(publish(args)),
    }
}

fn parse_address(text: &str) -> anyhow::Result<Address> {
    text.parse::<Address>()
        .map_err(|e| bad_input(e.to_string()))
}

fn parse_sizes(text: &str) -> anyhow::Result<Sizes> {
    text.parse::<Sizes>().map_err(bad_input)
}

fn emit(line: serde_json::Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// One transport's run: a subscriber process, one publisher process, `messages` of `payload`.
fn measure(
    exe: &std::path::Path,
    address: &str,
    payload: usize,
    messages: u64,
) -> anyhow::Result<(f64, f64, u64)> {
    let sizes = format!("fixed:{payload}");
    let count = messages.to_string();
    let mut subscriber = PeerProcess::spawn(
        exe,
        &[
            "bench",
            "transport-peer",
            "subscribe",
            "--address",
            address,
            "--total",
            &count,
            "--sizes",
            &sizes,
            "--idle-exit-ms",
            "10000",
        ],
    )?;
    let ready = subscriber.next_event("ready")?;
    let bound = ready["address"]
        .as_str()
        .context("ready line without address")?
        .to_string();
    let mut publisher = PeerProcess::spawn(
        exe,
        &[
            "bench",
            "transport-peer",
            "publish",
            "--address",
            &bound,
            "--name",
            "bench",
            "--messages",
            &count,
            "--sizes",
            &sizes,
            "--same-payload",
        ],
    )?;
    let done = subscriber.next_event("done")?;
    let _ = publisher.next_event("done");
    let _ = publisher.child.wait();
    let _ = subscriber.child.wait();
    let received = done["received"].as_u64().unwrap_or(0);
    let seconds = done["seconds"].as_f64().unwrap_or(0.0).max(1e-9);
    // The clock starts at the first message, so count the messages after it.
    let timed = received.saturating_sub(1) as f64;
    Ok((
        timed * payload as f64 / seconds / 1e6,
        timed / seconds,
        messages - received,
    ))
}

pub fn bench(args: TransportBenchArgs) -> anyhow::Result<()> {
    if args.payload == 0 || args.payload > headstart_transport::probe::MIXED_MAX * 8 {
        return Err(bad_input(format!(
            "--payload must be 1..={} bytes",
            headstart_transport::probe::MIXED_MAX * 8
        )));
    }
    if args.messages < 2 {
        return Err(bad_input("--messages must be at least 2"));
    }
    let exe = std::env::current_exe()?;
    let channel = format!("bench-{}", std::process::id());
    let (shm_mb_s, shm_msgs_s, shm_lost) = measure(
        &exe,
        &format!("shm://{channel}"),
        args.payload,
        args.messages,
    )?;
    let (grpc_mb_s, grpc_msgs_s, grpc_lost) =
        measure(&exe, "grpc://127.0.0.1:0", args.payload, args.messages)?;
    let _ = args.json;
    emit(json!({
        "payload": args.payload,
        "messages": args.messages,
        "shm_mb_s": (shm_mb_s * 10.0).round() / 10.0,
        "grpc_mb_s": (grpc_mb_s * 10.0).round() / 10.0,
        "shm_msgs_s": shm_msgs_s.round(),
        "grpc_msgs_s": grpc_msgs_s.round(),
        "lost": shm_lost + grpc_lost,
    }));
    Ok(())
}
