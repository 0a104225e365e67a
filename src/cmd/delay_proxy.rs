//! `headstart delay-proxy --listen HOST:PORT --to HOST:PORT --delay-ms D` (hidden: a test
//! and benchmark tool): a TCP proxy that adds a fixed one-way delay in each direction, the
//! stand-in for a long network link where the kernel has no `netem` qdisc
//! (scripts/multihost-test.sh puts it between actors and the buffer server).
//!
//! Every chunk read from one side is stamped with its arrival time and written to the other
//! side no earlier than arrival + D, in arrival order, so a byte stream (an HTTP/2
//! connection with its many streams, pings and window updates) arrives intact and in order,
//! only later: a round trip through the proxy costs at least 2 D. Bandwidth is not limited.
//! A side's end of stream (half close) is forwarded after the chunks before it; an error on
//! either side closes both. The target is resolved and dialled per connection, so a
//! restarted target (a new container address behind the same name) is reached again.
//!
//! Prints one JSON line `{"event":"ready","address":"HOST:PORT",...}` on stdout once it
//! listens (with `--listen HOST:0`, the port the system picked).

use std::time::Duration;

use anyhow::Context;
use bytes::Bytes;
use clap::Args;
use serde_json::json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

use super::bad_input;

/// The most bytes one read takes; a chunk is forwarded as it was read.
const CHUNK_BYTES: usize = 64 << 10;
/// Chunks in flight per direction (at most 16 MiB): when the writing side is slower than
/// the reading side, the reader waits rather than the proxy buffering without bound.
const QUEUE_CHUNKS: usize = 256;

#[derive(Args, Debug)]
pub struct DelayProxyArgs {
    /// Address to listen on, `HOST:PORT` (port 0: any free port; the ready line names it).
    #[arg(long)]
    pub listen: String,
    /// Where to forward each connection, `HOST:PORT` (a name is resolved per connection).
    #[arg(long)]
    pub to: String,
    /// One-way delay added in each direction, milliseconds (0: a plain relay).
    #[arg(long, default_value_t = 0)]
    pub delay_ms: u64,
}

pub fn run(args: DelayProxyArgs) -> anyhow::Result<()> {
    let listen: std::net::SocketAddr = args
        .listen
        .parse()
        .map_err(|_| bad_input(format!("--listen {:?}: expected HOST:PORT", args.listen)))?;
    match args.to.rsplit_once(':') {
        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => {}
        _ => {
            return Err(bad_input(format!("--to {:?}: expected HOST:PORT", args.to)));
        }
    }
    let delay = Duration::from_millis(args.delay_ms);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    runtime.block_on(async {
        let listener = TcpListener::bind(listen)
            .await
            .with_context(|| format!("--listen {listen}: cannot bind"))?;
        let address = listener.local_addr()?;
        println!(
            "{}",
            json!({
                "event": "ready",
                "address": address.to_string(),
                "to": args.to,
                "delay_ms": args.delay_ms,
            })
        );
        let shutdown = CancellationToken::new();
        tokio::spawn(super::cancel_on_signal(shutdown.clone()));
        tokio::select! {
            served = serve(listener, args.to.clone(), delay) => served,
            _ = shutdown.cancelled() => Ok(()),
        }
    })
}

/// Accepts connections on `listener` and relays each to `to` with `delay` each way, until
/// accepting fails.
pub async fn serve(listener: TcpListener, to: String, delay: Duration) -> anyhow::Result<()> {
    loop {
        let (inbound, peer) = listener.accept().await.context("accepting a connection")?;
        let to = to.clone();
        tokio::spawn(async move {
            match relay(inbound, &to, delay).await {
                Ok(()) => tracing::debug!(%peer, "connection closed"),
                Err(error) => tracing::info!(%peer, to, %error, "connection ended"),
            }
        });
    }
}

/// One connection: dials `to`, then pipes each direction with the delay until both ends
/// have closed (or either fails, which drops both sockets).
async fn relay(inbound: TcpStream, to: &str, delay: Duration) -> std::io::Result<()> {
    let outbound = TcpStream::connect(to).await?;
    // Small frames (HTTP/2 pings, window updates, headers) must not wait on Nagle.
    inbound.set_nodelay(true)?;
    outbound.set_nodelay(true)?;
    let (in_read, in_write) = inbound.into_split();
    let (out_read, out_write) = outbound.into_split();
    tokio::try_join!(
        pipe(in_read, out_write, delay),
        pipe(out_read, in_write, delay)
    )?;
    Ok(())
}

/// One direction: a reader stamps each chunk with its due time (arrival + delay) and queues
/// it; a writer forwards the queue in order, each chunk at its due time, and shuts the
/// write side down after the last one once the reader saw the end of the stream.
async fn pipe(
    mut from: OwnedReadHalf,
    mut to: OwnedWriteHalf,
    delay: Duration,
) -> std::io::Result<()> {
    let (queue, mut due) = mpsc::channel::<(Instant, Bytes)>(QUEUE_CHUNKS);
    let read = async move {
        let mut buf = vec![0u8; CHUNK_BYTES];
        loop {
            let n = from.read(&mut buf).await?;
            if n == 0 {
                // Dropping the queue's sender tells the writer the stream ended.
                return Ok(());
            }
            let chunk = Bytes::copy_from_slice(&buf[..n]);
            if queue.send((Instant::now() + delay, chunk)).await.is_err() {
                return Err(std::io::Error::other("the writing side is gone"));
            }
        }
    };
    let write = async move {
        while let Some((at, chunk)) = due.recv().await {
            tokio::time::sleep_until(at).await;
            to.write_all(&chunk).await?;
        }
        to.shutdown().await
    };
    tokio::try_join!(read, write)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// A proxy with `delay` in front of a TCP echo server, both on loopback; returns the
    /// proxy's address.
    async fn echo_behind_proxy(delay: Duration) -> std::net::SocketAddr {
        let echo = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let echo_address = echo.local_addr().unwrap();
        tokio::spawn(async move {
            loop {
                let (socket, _) = echo.accept().await.unwrap();
                tokio::spawn(async move {
                    let (mut read, mut write) = socket.into_split();
                    tokio::io::copy(&mut read, &mut write).await.unwrap();
                    write.shutdown().await.unwrap();
                });
            }
        });
        let proxy = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let proxy_address = proxy.local_addr().unwrap();
        tokio::spawn(serve(proxy, echo_address.to_string(), delay));
        proxy_address
    }

    /// 4 MiB of seeded bytes, written in pieces of random size while the echo comes back
    /// through the proxy (both directions busy at once), then a half close: every byte comes
    /// back, in order, the end of stream too, and the first byte no earlier than a round
    /// trip (2 x the delay) after it was sent.
    #[tokio::test]
    async fn bytes_come_back_intact_in_order_and_not_before_the_delay() {
        let delay = Duration::from_millis(30);
        let proxy = echo_behind_proxy(delay).await;
        let mut rng = Pcg64::seed_from_u64(17);
        let sent: Vec<u8> = (0..4 << 20).map(|_| rng.random()).collect();
        let socket = TcpStream::connect(proxy).await.unwrap();
        let (mut read, mut write) = socket.into_split();
        let started = Instant::now();
        let pieces = sent.clone();
        let writer = tokio::spawn(async move {
            let mut rest = &pieces[..];
            while !rest.is_empty() {
                let n = rng.random_range(1..=100_000).min(rest.len());
                write.write_all(&rest[..n]).await.unwrap();
                rest = &rest[n..];
            }
            write.shutdown().await.unwrap();
        });
        let mut first = [0u8; 1];
        read.read_exact(&mut first).await.unwrap();
        let round_trip = started.elapsed();
        let mut back = first.to_vec();
        read.read_to_end(&mut back).await.unwrap();
        writer.await.unwrap();
        assert_eq!(back.len(), sent.len(), "every byte came back");
        assert!(back == sent, "the bytes came back unchanged and in order");
        assert!(
            round_trip >= 2 * delay,
            "the first byte came back after {round_trip:?}, before the round trip of {:?}",
            2 * delay
        );
    }

    /// Each of several small messages, sent one at a time and answered, takes at least a
    /// round trip: the delay applies to every chunk, not only to a connection's first.
    #[tokio::test]
    async fn every_message_waits_the_delay_each_way() {
        let delay = Duration::from_millis(20);
        let proxy = echo_behind_proxy(delay).await;
        let mut socket = TcpStream::connect(proxy).await.unwrap();
        for i in 0u8..5 {
            let started = Instant::now();
            socket.write_all(&[i; 3]).await.unwrap();
            let mut back = [0u8; 3];
            socket.read_exact(&mut back).await.unwrap();
            assert_eq!(back, [i; 3]);
            assert!(
                started.elapsed() >= 2 * delay,
                "message {i}: {:?}",
                started.elapsed()
            );
        }
    }

    /// A target that refuses: that connection closes, and the proxy goes on serving.
    #[tokio::test]
    async fn a_refused_target_closes_the_connection_and_the_proxy_keeps_serving() {
        // A port that was free a moment ago: nothing listens there.
        let closed = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let target = closed.local_addr().unwrap();
        drop(closed);
        let proxy = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let address = proxy.local_addr().unwrap();
        tokio::spawn(serve(proxy, target.to_string(), Duration::ZERO));
        for _ in 0..2 {
            let mut socket = TcpStream::connect(address).await.unwrap();
            let mut back = Vec::new();
            // Closed without a byte: end of stream, or a reset.
            let read = socket.read_to_end(&mut back).await;
            assert!(back.is_empty(), "{read:?}");
        }
    }

    #[test]
    fn bad_addresses_are_bad_input_naming_the_flag() {
        for (listen, to, flag) in [
            ("nowhere", "127.0.0.1:1", "--listen"),
            ("127.0.0.1:0", "buffer-server", "--to"),
            ("127.0.0.1:0", "buffer-server:port", "--to"),
        ] {
            let error = run(DelayProxyArgs {
                listen: listen.into(),
                to: to.into(),
                delay_ms: 0,
            })
            .unwrap_err();
            assert!(crate::cmd::is_bad_input(&error), "{error:#}");
            assert!(error.to_string().contains(flag), "{error:#}");
        }
    }
}
