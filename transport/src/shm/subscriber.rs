//! The subscribing end of an shm channel.

use std::fs::File;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use tokio::sync::mpsc;

use super::frames::{self, FIN_ACK_BASE, HELLO_BASE};
use super::reassembly::{Accepted, Reassembler};
use super::{MAX_PUBLISHERS, liveness};
use crate::{Envelope, TransportError};

/// Batches of messages buffered between shared memory and the consumer. Messages cross
/// the thread boundary in batches (whatever one wake-up drained, up to the limits below)
/// so the consumer is woken once per batch, not once per message.
const QUEUE: usize = 8;
const BATCH_MESSAGES: usize = 64;
const BATCH_BYTES: usize = 4 << 20;
/// An idle consumer is handed a batch before the pass ends once it holds this much, so
/// it is not idle while a long pass drains many publishers. Below it, messages wait for
/// the end of the pass (a few chunks' copies at most).
const EARLY_BATCH_BYTES: usize = 256 << 10;
/// How long the thread sleeps in `timed_wait` when nothing happens (it checks for shutdown
/// at least this often).
const IDLE_WAIT: Duration = Duration::from_millis(100);

/// Receives messages from up to [`MAX_PUBLISHERS`] shm publishers.
pub struct ShmSubscriber {
    name: String,
    batches: mpsc::Receiver<Vec<Envelope>>,
    /// The rest of the batch being handed out.
    pending: std::collections::VecDeque<Envelope>,
    shutdown: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    stale_nodes_removed: u64,
}

impl ShmSubscriber {
    /// Claims the channel (one subscriber per name), cleans what dead processes left
    /// behind, creates the services and starts receiving.
    pub fn bind(channel: &str) -> Result<Self, TransportError> {
        crate::address::validate_shm_name(channel).map_err(|reason| {
            TransportError::BadAddress {
                address: format!("shm://{channel}"),
                reason,
            }
        })?;
        let lock = claim(channel)?;
        let (tx, batches) = mpsc::channel(QUEUE);
        // A std channel: `bind` may run inside or outside a tokio runtime.
        let (started_tx, started_rx) = std::sync::mpsc::sync_channel(1);
        let shutdown = Arc::new(AtomicBool::new(false));
        let worker = Worker {
            channel: channel.to_string(),
            _lock: lock,
            batches: tx,
            shutdown: shutdown.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("shm-sub".into())
            .spawn(move || worker.run(started_tx))
            .map_err(|source| TransportError::Io {
                path: "spawning the shm subscriber thread".into(),
                source,
            })?;
        match started_rx.recv() {
            Ok(Ok(stale_nodes_removed)) => Ok(Self {
                name: channel.to_string(),
                batches,
                pending: Default::default(),
                shutdown,
                thread: Some(thread),
                stale_nodes_removed,
            }),
            Ok(Err(error)) => Err(error),
            Err(_) => Err(TransportError::shm(
                "subscriber thread",
                "exited while starting",
            )),
        }
    }

    /// The channel name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// iceoryx2 nodes of dead processes that `bind` cleaned up.
    pub fn stale_nodes_removed(&self) -> u64 {
        self.stale_nodes_removed
    }

    /// The next message from any publisher.
    pub async fn recv(&mut self) -> Option<Envelope> {
        if self.pending.is_empty() {
            self.pending.extend(self.batches.recv().await?);
        }
        self.pending.pop_front()
    }
}

impl Drop for ShmSubscriber {
    fn drop(&mut self) {
        self.shutdown.store(true, Ordering::Release);
        // Closing the queue unblocks a worker waiting for room in it.
        self.batches.close();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The subscriber lock; a short retry tolerates publishers' momentary liveness probes.
fn claim(channel: &str) -> Result<File, TransportError> {
    let path = liveness::subscriber_lock_path(channel);
    let deadline = Instant::now() + Duration::from_millis(300);
    loop {
        if let Some(lock) = liveness::try_hold(&path)? {
            return Ok(lock);
        }
        if Instant::now() > deadline {
            return Err(TransportError::SubscriberExists {
                address: format!("shm://{channel}"),
            });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

struct Worker {
    channel: String,
    /// Held (never read): tells publishers this subscriber is alive.
    _lock: File,
    batches: mpsc::Sender<Vec<Envelope>>,
    shutdown: Arc<AtomicBool>,
}

impl Worker {
    fn run(self, started: std::sync::mpsc::SyncSender<Result<u64, TransportError>>) {
        let setup = || -> Result<_, TransportError> {
            let node = frames::node("subscriber")?;
            // Stale state: ports and segments of processes that died without cleaning up.
            let cleaned = node.try_cleanup_dead_nodes();
            if cleaned.cleanups > 0 {
                tracing::info!(channel = %self.channel, nodes = cleaned.cleanups, "removed stale iceoryx2 nodes");
            }
            let subscriber = frames::frames(&node, &self.channel, true)?
                .subscriber_builder()
                .create()
                .map_err(|e| TransportError::shm("creating the subscriber port", e))?;
            let wake = frames::event(&node, &self.channel, "wake", true)?
                .listener_builder()
                .create()
                .map_err(|e| TransportError::shm("creating the wake listener", e))?;
            let ready = frames::event(&node, &self.channel, "ready", true)?
                .notifier_builder()
                .create()
                .map_err(|e| TransportError::shm("creating the ready notifier", e))?;
            Ok((node, subscriber, wake, ready, cleaned.cleanups))
        };
        let (_node, subscriber, wake, ready, cleanups) = match setup() {
            Ok(ports) => ports,
            Err(error) => {
                let _ = started.send(Err(error));
                return;
            }
        };
        let _ = started.send(Ok(cleanups));

        let mut reassembler = Reassembler::default();
        let mut hellos = Vec::new();
        let mut fin_acks = Vec::new();
        while !self.shutdown.load(Ordering::Acquire) {
            hellos.clear();
            let waited = wake.timed_wait(
                |event| {
                    let id = event.id.as_value();
                    if (HELLO_BASE..HELLO_BASE + MAX_PUBLISHERS).contains(&id) {
                        hellos.push(id - HELLO_BASE);
                    }
                },
                IDLE_WAIT,
            );
            if let Err(error) = waited {
                tracing::error!(?error, channel = %self.channel, "shm wake wait failed");
                return;
            }
            if !hellos.is_empty() {
                // Connect to the new publishers first, then tell each it may send.
                if let Err(error) = subscriber.update_connections() {
                    tracing::error!(?error, "shm update_connections failed");
                    return;
                }
                for &slot in &hellos {
                    let _ = ready.notify_with_custom_event_id(EventId::new(HELLO_BASE + slot));
                }
            }
            fin_acks.clear();
            let mut batch = Vec::new();
            let mut batch_bytes = 0;
            loop {
                let sample = match subscriber.receive() {
                    Ok(Some(sample)) => sample,
                    Ok(None) => break,
                    Err(error) => {
                        tracing::error!(?error, "shm receive failed");
                        return;
                    }
                };
                let accepted = reassembler.accept(sample.user_header(), sample.payload());
                drop(sample);
                match accepted {
                    Accepted::Fin(slot) => fin_acks.push(slot),
                    Accepted::Pending | Accepted::Dropped => {}
                    Accepted::Message(envelope) => {
                        batch_bytes += envelope.payload.len();
                        batch.push(envelope);
                        // Whatever this pass drains goes over in one batch (one wake-up of the
                        // consumer, not one per message); an idle consumer (empty queue) gets
                        // the batch early once it is worth a wake-up, so it works meanwhile.
                        let consumer_idle = self.batches.capacity() == QUEUE;
                        let full = batch.len() >= BATCH_MESSAGES || batch_bytes >= BATCH_BYTES;
                        let worth_waking = batch_bytes >= EARLY_BATCH_BYTES;
                        if (full || (consumer_idle && worth_waking))
                            && !self.hand_over(&mut batch, &mut batch_bytes)
                        {
                            return;
                        }
                    }
                }
            }
            // Everything before a FIN must be handed over before the FIN is confirmed.
            if !self.hand_over(&mut batch, &mut batch_bytes) {
                return;
            }
            for &slot in &fin_acks {
                let _ = ready.notify_with_custom_event_id(EventId::new(FIN_ACK_BASE + slot));
            }
        }
    }
}

impl Worker {
    /// Hands the batch to the consumer; false once the consumer is gone. Blocking here is the
    /// backpressure: while the consumer is behind, publishers' buffers fill and they wait.
    fn hand_over(&self, batch: &mut Vec<Envelope>, batch_bytes: &mut usize) -> bool {
        *batch_bytes = 0;
        batch.is_empty() || self.batches.blocking_send(std::mem::take(batch)).is_ok()
    }
}
