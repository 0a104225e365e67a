//! `headstart bench transport`, and the publisher/subscriber peers it (and the transport
//! test suite in `tests/transport.rs`) runs as separate processes.
//!
//! Peers report on stdout as JSON lines: the subscriber first prints
//! `{"event":"ready","address":..}`, both print `{"event":"done",..}` at the end, and a
//! reconnecting publisher prints `{"event":"error",..}` for each failure it survives.

use std::collections::BTreeMap;
use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use bytes::Bytes;
use clap::{Args, Subcommand};
use headstart_transport::probe::PeerProcess;
use headstart_transport::probe::{self, Sizes};
use headstart_transport::{Address, AnyPublisher, AnySubscriber, Publisher, Subscriber};
use serde_json::json;

use super::bad_input;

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

#[derive(Args)]
pub struct SubscribeArgs {
    /// `grpc://host:port` (port 0 picks one; the ready line says which) or `shm://<name>`.
    #[arg(long)]
    address: String,
    /// Stop after this many messages in all.
    #[arg(long)]
    total: Option<u64>,
    /// Stop after this long without a message (once at least one arrived).
    #[arg(long, default_value_t = 0)]
    idle_exit_ms: u64,
    /// Check every payload byte against the deterministic generator.
    #[arg(long)]
    verify: bool,
    /// Seed and size distribution the publishers use (for --verify).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value = "mixed")]
    sizes: String,
    /// Sleep this long per message: a slow consumer.
    #[arg(long, default_value_t = 0)]
    delay_us: u64,
    /// Give up after this long in all.
    #[arg(long, default_value_t = 300)]
    timeout_s: u64,
    /// Keep serving this long after the summary, so publishers get their FIN confirmed.
    #[arg(long, default_value_t = 1000)]
    linger_ms: u64,
}

#[derive(Args)]
pub struct PublishArgs {
    #[arg(long)]
    address: String,
    /// Publisher name (unique per subscriber).
    #[arg(long)]
    name: String,
    /// Messages to send in all (across reconnections).
    #[arg(long)]
    messages: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value = "mixed")]
    sizes: String,
    /// Pause between messages.
    #[arg(long, default_value_t = 0)]
    interval_us: u64,
    /// Send the payload of message 0 every time (benchmarks: no generation cost per
    /// message; the subscriber must not --verify).
    #[arg(long)]
    same_payload: bool,
    /// On failure, reconnect with backoff and go on in a new session instead of exiting.
    #[arg(long)]
    reconnect: bool,
    /// Give up reconnecting after this long.
    #[arg(long, default_value_t = 60)]
    reconnect_timeout_s: u64,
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

async fn subscribe(args: SubscribeArgs) -> anyhow::Result<()> {
    let address = parse_address(&args.address)?;
    let sizes = parse_sizes(&args.sizes)?;
    let mut subscriber = AnySubscriber::bind(&address).await?;
    let stale_nodes_removed = match &subscriber {
        AnySubscriber::Shm(shm) => shm.stale_nodes_removed(),
        AnySubscriber::Grpc(_) => 0,
    };
    emit(
        json!({"event": "ready", "address": subscriber.address().to_string(), "stale_nodes_removed": stale_nodes_removed}),
    );

    let deadline = Instant::now() + Duration::from_secs(args.timeout_s);
    let mut sessions: BTreeMap<(String, u64), u64> = BTreeMap::new();
    let (mut received, mut bytes, mut gaps) = (0u64, 0u64, 0u64);
    let mut errors: Vec<String> = Vec::new();
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    loop {
        if args.total.is_some_and(|total| received >= total) {
            break;
        }
        let wait = if args.idle_exit_ms > 0 && received > 0 {
            Duration::from_millis(args.idle_exit_ms)
        } else {
            deadline.saturating_duration_since(Instant::now())
        };
        let envelope = match tokio::time::timeout(wait, subscriber.recv()).await {
            Ok(Some(envelope)) => envelope,
            Ok(None) => break,
            Err(_) => break,
        };
        last = Instant::now();
        first.get_or_insert(last);
        let expected = sessions
            .entry((envelope.publisher.clone(), envelope.session))
            .or_insert(0);
        if envelope.sequence != *expected {
            gaps += 1;
            if errors.len() < 10 {
                errors.push(format!(
                    "{} session {}: sequence {} where {} was expected",
                    envelope.publisher, envelope.session, envelope.sequence, expected
                ));
            }
        }
        *expected = envelope.sequence + 1;
        if args.verify
            && envelope.payload[..]
                != probe::payload(args.seed, &envelope.publisher, envelope.sequence, sizes)[..]
            && errors.len() < 10
        {
            errors.push(format!(
                "{} sequence {}: payload of {} bytes differs",
                envelope.publisher,
                envelope.sequence,
                envelope.payload.len()
            ));
        }
        received += 1;
        bytes += envelope.payload.len() as u64;
        if args.delay_us > 0 {
            tokio::time::sleep(Duration::from_micros(args.delay_us)).await;
        }
        if Instant::now() > deadline {
            errors.push("timeout".into());
            break;
        }
    }
    let seconds = first.map(|f| (last - f).as_secs_f64()).unwrap_or(0.0);
    let sessions: Vec<_> = sessions
        .iter()
        .map(|((publisher, session), next)| json!({"publisher": publisher, "session": session.to_string(), "messages": next}))
        .collect();
    emit(
        json!({"event": "done", "received": received, "bytes": bytes, "seconds": seconds, "gaps": gaps, "errors": errors, "sessions": sessions}),
    );
    let linger = tokio::time::sleep(Duration::from_millis(args.linger_ms));
    tokio::pin!(linger);
    loop {
        tokio::select! {
            _ = &mut linger => break,
            more = subscriber.recv() => if more.is_none() { break },
        }
    }
    Ok(())
}

async fn publish(args: PublishArgs) -> anyhow::Result<()> {
    let address = parse_address(&args.address)?;
    let sizes = parse_sizes(&args.sizes)?;
    let started = Instant::now();
    let (mut sent_total, mut confirmed_total, mut session_count) = (0u64, 0u64, 0u64);
    let mut errors = Vec::new();
    'sessions: while sent_total < args.messages {
        let mut publisher = connect_with_backoff(
            &address,
            &args.name,
            args.reconnect,
            args.reconnect_timeout_s,
        )
        .await?;
        session_count += 1;
        let mut sequence = 0u64;
        let fixed_payload = Bytes::from(probe::payload(args.seed, &args.name, 0, sizes));
        while sent_total < args.messages {
            let payload = if args.same_payload {
                fixed_payload.clone()
            } else {
                Bytes::from(probe::payload(args.seed, &args.name, sequence, sizes))
            };
            if let Err(error) = publisher.send(payload).await {
                emit(
                    json!({"event": "error", "message": error.to_string(), "after_ms": started.elapsed().as_millis() as u64}),
                );
                errors.push(error.to_string());
                if !args.reconnect {
                    break 'sessions;
                }
                continue 'sessions;
            }
            sequence += 1;
            sent_total += 1;
            if args.interval_us > 0 {
                tokio::time::sleep(Duration::from_micros(args.interval_us)).await;
            }
        }
        match publisher.finish().await {
            Ok(confirmed) => confirmed_total += confirmed,
            Err(error) => {
                emit(
                    json!({"event": "error", "message": error.to_string(), "after_ms": started.elapsed().as_millis() as u64}),
                );
                errors.push(error.to_string());
                if !args.reconnect {
                    break;
                }
            }
        }
    }
    emit(
        json!({"event": "done", "name": args.name, "sent": sent_total, "confirmed": confirmed_total, "sessions": session_count, "errors": errors, "seconds": started.elapsed().as_secs_f64()}),
    );
    if errors.is_empty() {
        Ok(())
    } else {
        bail!("publisher {} saw {} errors", args.name, errors.len())
    }
}

async fn connect_with_backoff(
    address: &Address,
    name: &str,
    reconnect: bool,
    timeout_s: u64,
) -> anyhow::Result<AnyPublisher> {
    let deadline = Instant::now() + Duration::from_secs(timeout_s);
    let mut backoff = Duration::from_millis(20);
    loop {
        match AnyPublisher::connect(address, name).await {
            Ok(publisher) => return Ok(publisher),
            Err(error) if reconnect && Instant::now() < deadline => {
                tracing::info!(%error, "reconnecting");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_millis(500));
            }
            Err(error) => return Err(error.into()),
        }
    }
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
