//! The publishing end of an shm channel.

use std::fs::File;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use bytes::Bytes;
use iceoryx2::port::BackpressureAction;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use tokio::sync::oneshot;

use super::MAX_PUBLISHERS;
use super::frames::{self, FIN_ACK_BASE, FrameHeader, FramePublisher, HELLO_BASE, WAKE_DATA};
use super::liveness;
use super::outbox::{self, Inbox, Outbox};
use crate::error::{MAX_MESSAGE_BYTES, MAX_PUBLISHER_NAME, validate_publisher_name};
use crate::{TransportError, probe};

/// How long a publisher waits for a live subscriber to answer its hello or its FIN.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(30);
/// Messages queued between `send` and the thread that owns the ports.
const COMMAND_QUEUE: usize = 32;
/// Wake the subscriber at least every this many chunks (half its per-publisher buffer).
const NOTIFY_EVERY_CHUNKS: usize = frames::SUBSCRIBER_BUFFER / 2;
/// How often a blocked or sending publisher checks that the subscriber is still alive.
const LIVENESS_INTERVAL: Duration = Duration::from_millis(50);

enum Command {
    Send(Bytes),
    Finish(oneshot::Sender<Result<u64, TransportError>>),
}

/// Streams messages into one shm subscriber.
pub struct ShmPublisher {
    commands: Outbox<Command>,
    failure: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    address: String,
}

impl ShmPublisher {
    /// Takes a free slot, opens the channel and completes the handshake with the subscriber.
    pub async fn connect(channel: &str, name: &str) -> Result<Self, TransportError> {
        validate_publisher_name(name)?;
        let address = format!("shm://{channel}");
        if !liveness::is_held(&liveness::subscriber_lock_path(channel)) {
            return Err(TransportError::NoSubscriber {
                address,
                reason: "no live subscriber process holds the channel".into(),
            });
        }
        let (slot, slot_lock) = take_slot(channel)?;
        let (commands, command_rx) = outbox::outbox(COMMAND_QUEUE);
        let (ready_tx, ready_rx) = oneshot::channel();
        let failure = std::sync::Arc::new(std::sync::Mutex::new(None));
        let worker = Worker {
            channel: channel.to_string(),
            name: name.to_string(),
            slot,
            _slot_lock: slot_lock,
            session: probe::random_session(),
            failure: failure.clone(),
        };
        std::thread::Builder::new()
            .name(format!("shm-pub-{slot}"))
            .spawn(move || worker.run(command_rx, ready_tx))
            .map_err(|source| TransportError::Io {
                path: "spawning the shm publisher thread".into(),
                source,
            })?;
        match ready_rx.await {
            Ok(Ok(())) => Ok(Self {
                commands,
                failure,
                address,
            }),
            Ok(Err(error)) => Err(error),
            Err(_) => Err(TransportError::shm(
                "publisher thread",
                "exited during the handshake",
            )),
        }
    }

    /// Queues one message; waits while the subscriber is behind.
    pub async fn send(&mut self, payload: Bytes) -> Result<(), TransportError> {
        if payload.len() > MAX_MESSAGE_BYTES {
            return Err(TransportError::MessageTooLarge {
                len: payload.len(),
                limit: MAX_MESSAGE_BYTES,
            });
        }
        if self.commands.send(Command::Send(payload)).await.is_err() {
            return Err(self.failure());
        }
        Ok(())
    }

    /// Sends the FIN frame and waits until the subscriber confirms it consumed everything.
    pub async fn finish(self) -> Result<u64, TransportError> {
        let (reply_tx, reply_rx) = oneshot::channel();
        if self.commands.send(Command::Finish(reply_tx)).await.is_err() {
            return Err(self.failure());
        }
        reply_rx.await.unwrap_or_else(|_| Err(self.failure()))
    }

    fn failure(&self) -> TransportError {
        let reason = self
            .failure
            .lock()
            .unwrap()
            .clone()
            .unwrap_or_else(|| "publisher thread ended".into());
        TransportError::SubscriberGone {
            address: self.address.clone(),
            reason,
        }
    }
}

/// The smallest free slot, held by an exclusive lock for the life of the publisher.
fn take_slot(channel: &str) -> Result<(usize, File), TransportError> {
    for slot in 0..MAX_PUBLISHERS {
        if let Some(lock) = liveness::try_hold(&liveness::publisher_lock_path(channel, slot))? {
            return Ok((slot, lock));
        }
    }
    Err(TransportError::TooManyPublishers {
        address: format!("shm://{channel}"),
        max: MAX_PUBLISHERS,
    })
}

struct Worker {
    channel: String,
    name: String,
    slot: usize,
    /// Held (never read) so the subscriber and other publishers see this slot as taken.
    _slot_lock: File,
    session: u64,
    failure: std::sync::Arc<std::sync::Mutex<Option<String>>>,
}

/// The iceoryx2 ports, owned by the worker thread.
struct Ports {
    publisher: FramePublisher,
    wake: Notifier<ipc::Service>,
    ready: Listener<ipc::Service>,
    subscriber_lock: PathBuf,
    last_liveness_check: Instant,
    /// Chunks sent since the last wake notification.
    unnotified_chunks: usize,
}

impl Worker {
    fn run(self, commands: Inbox<Command>, ready: oneshot::Sender<Result<(), TransportError>>) {
        // The node must outlive its ports: keep it on this stack frame.
        let node = match frames::node("publisher") {
            Ok(node) => node,
            Err(error) => {
                let _ = ready.send(Err(error));
                return;
            }
        };
        let mut ports = match self.open(&node).and_then(|ports| self.handshake(ports)) {
            Ok(ports) => ports,
            Err(error) => {
                let _ = ready.send(Err(error));
                return;
            }
        };
        let _ = ready.send(Ok(()));
        let mut sent = 0u64;
        let mut batch = std::collections::VecDeque::new();
        loop {
            if !commands.try_take_all(&mut batch) {
                // Wake the subscriber before going idle, so nothing sent sits unnoticed.
                if let Err(error) = self.flush_wake(&mut ports) {
                    *self.failure.lock().unwrap() = Some(error.to_string());
                    return;
                }
                if !commands.take_all(&mut batch) {
                    return;
                }
            }
            while let Some(command) = batch.pop_front() {
                let outcome = match command {
                    Command::Send(payload) => self
                        .send_message(&mut ports, sent, &payload)
                        .map(|()| sent += 1),
                    Command::Finish(reply) => {
                        let _ = reply.send(self.finish(&mut ports, sent));
                        return;
                    }
                };
                if let Err(error) = outcome {
                    *self.failure.lock().unwrap() = Some(error.to_string());
                    return;
                }
            }
        }
    }

    fn open(&self, node: &iceoryx2::node::Node<ipc::Service>) -> Result<Ports, TransportError> {
        let frames = frames::frames(node, &self.channel, false)?;
        let subscriber_lock = liveness::subscriber_lock_path(&self.channel);
        let probe_path = subscriber_lock.clone();
        let publisher = frames
            .publisher_builder()
            .initial_max_slice_len(frames::chunk_bytes())
            .allocation_strategy(AllocationStrategy::Static)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &iceoryx2::port::BackpressureInfo| {
                // The subscriber's buffer for us is full: wait for it to drain, sleeping
                // (never spinning), and give up only if its process has died.
                if info.retries % 64 == 63 && !liveness::is_held(&probe_path) {
                    return BackpressureAction::DiscardDataAndFail;
                }
                std::thread::sleep(Duration::from_micros(5 * info.retries.min(100)));
                BackpressureAction::Retry
            })
            .create()
            .map_err(|e| TransportError::shm("creating the publisher port", e))?;
        let wake = frames::event(node, &self.channel, "wake", false)?
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::shm("creating the wake notifier", e))?;
        let ready = frames::event(node, &self.channel, "ready", false)?
            .listener_builder()
            .create()
            .map_err(|e| TransportError::shm("creating the ready listener", e))?;
        Ok(Ports {
            publisher,
            wake,
            ready,
            subscriber_lock,
            last_liveness_check: Instant::now(),
            unnotified_chunks: 0,
        })
    }

    /// Announce the slot until the subscriber says it has connected to this publisher.
    fn handshake(&self, ports: Ports) -> Result<Ports, TransportError> {
        self.await_answer(&ports, HELLO_BASE + self.slot, true, "hello")?;
        ports
            .publisher
            .update_connections()
            .map_err(|e| TransportError::shm("updating connections", e))?;
        Ok(ports)
    }

    /// Waits on the ready event for `event_id`; when `resend_hello`, repeats the hello
    /// meanwhile (the subscriber may have been busy or not yet listening).
    fn await_answer(
        &self,
        ports: &Ports,
        event_id: usize,
        resend_hello: bool,
        what: &str,
    ) -> Result<(), TransportError> {
        let started = Instant::now();
        loop {
            if resend_hello {
                notify(&ports.wake, HELLO_BASE + self.slot)?;
            }
            let mut answered = false;
            ports
                .ready
                .timed_wait(
                    |event| answered |= event.id.as_value() == event_id,
                    Duration::from_millis(20),
                )
                .map_err(|e| TransportError::shm("waiting on the ready event", e))?;
            if answered {
                return Ok(());
            }
            if !liveness::is_held(&ports.subscriber_lock) {
                return Err(self.gone(format!("subscriber died before answering the {what}")));
            }
            if started.elapsed() > ANSWER_TIMEOUT {
                return Err(self.gone(format!("no answer to the {what} within {ANSWER_TIMEOUT:?}")));
            }
        }
    }

    fn send_message(
        &self,
        ports: &mut Ports,
        sequence: u64,
        payload: &[u8],
    ) -> Result<(), TransportError> {
        let chunk_bytes = frames::chunk_bytes();
        let chunk_count = payload.len().div_ceil(chunk_bytes).max(1);
        for chunk_index in 0..chunk_count {
            let piece = &payload[(chunk_index * chunk_bytes).min(payload.len())
                ..((chunk_index + 1) * chunk_bytes).min(payload.len())];
            self.send_chunk(
                ports,
                self.header(
                    chunk_index as u32,
                    chunk_count as u32,
                    sequence,
                    payload.len() as u64,
                ),
                piece,
            )?;
        }
        // A dead subscriber with room left in its buffer would swallow messages silently.
        if ports.last_liveness_check.elapsed() > LIVENESS_INTERVAL {
            ports.last_liveness_check = Instant::now();
            if !liveness::is_held(&ports.subscriber_lock) {
                return Err(self.gone("subscriber process died".into()));
            }
        }
        Ok(())
    }

    fn finish(&self, ports: &mut Ports, sent: u64) -> Result<u64, TransportError> {
        self.send_chunk(ports, self.header(0, 0, sent, 0), &[])?;
        self.flush_wake(ports)?;
        self.await_answer(ports, FIN_ACK_BASE + self.slot, false, "FIN")?;
        Ok(sent)
    }

    fn send_chunk(
        &self,
        ports: &mut Ports,
        header: FrameHeader,
        piece: &[u8],
    ) -> Result<(), TransportError> {
        let mut sample = ports
            .publisher
            .loan_slice_uninit(piece.len())
            .map_err(|e| TransportError::shm("loaning a sample", e))?;
        *sample.user_header_mut() = header;
        super::copy::to_shared(sample.payload_mut(), piece);
        // SAFETY: `to_shared` wrote every byte of the payload.
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(|e| self.gone(format!("send failed: {e:?}")))?;
        // One notification per few chunks instead of per message: a notify is a syscall,
        // and the subscriber drains everything each time it wakes. Notifying before half
        // its buffer is used guarantees it is awake before we could block on a full buffer.
        ports.unnotified_chunks += 1;
        if ports.unnotified_chunks >= NOTIFY_EVERY_CHUNKS {
            self.flush_wake(ports)?;
        }
        Ok(())
    }

    /// Notifies the subscriber if anything was sent since the last notification.
    fn flush_wake(&self, ports: &mut Ports) -> Result<(), TransportError> {
        if ports.unnotified_chunks > 0 {
            ports.unnotified_chunks = 0;
            notify(&ports.wake, WAKE_DATA)?;
        }
        Ok(())
    }

    fn header(
        &self,
        chunk_index: u32,
        chunk_count: u32,
        sequence: u64,
        message_len: u64,
    ) -> FrameHeader {
        let mut name = [0u8; MAX_PUBLISHER_NAME];
        name[..self.name.len()].copy_from_slice(self.name.as_bytes());
        FrameHeader {
            slot: self.slot as u32,
            chunk_index,
            chunk_count,
            name_len: self.name.len() as u32,
            session: self.session,
            sequence,
            message_len,
            name,
        }
    }

    fn gone(&self, reason: String) -> TransportError {
        TransportError::SubscriberGone {
            address: format!("shm://{}", self.channel),
            reason,
        }
    }
}

fn notify(notifier: &Notifier<ipc::Service>, id: usize) -> Result<(), TransportError> {
    notifier
        .notify_with_custom_event_id(EventId::new(id))
        .map(|_| ())
        .map_err(|e| TransportError::shm("notifying", e))
}
