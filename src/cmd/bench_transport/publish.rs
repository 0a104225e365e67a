//! `bench transport-peer publish`: sends deterministic messages, optionally reconnecting
//! with backoff in a new session after a failure, and prints a summary.

use std::time::{Duration, Instant};

use anyhow::bail;
use bytes::Bytes;
use clap::Args;
use headstart_transport::probe;
use headstart_transport::{Address, AnyPublisher, Publisher};
use serde_json::json;

use super::{emit, parse_address, parse_sizes};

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

pub(super) async fn publish(args: PublishArgs) -> anyhow::Result<()> {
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
