//! `bench transport-peer subscribe`: receives messages, checks their sequences (and with
//! `--verify` their payloads), prints the ready line and a summary.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use clap::Args;
use headstart_transport::probe;
use headstart_transport::{AnySubscriber, Subscriber};
use serde_json::json;

use super::{emit, parse_address, parse_sizes};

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

pub(super) async fn subscribe(args: SubscribeArgs) -> anyhow::Result<()> {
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
