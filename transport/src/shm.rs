//! The shared-memory transport: iceoryx2 publish-subscribe of the same frames gRPC carries.
//!
//! iceoryx2 is lossy and unforgiving by default (docs/RUST-STACK.md 2), so this module sets
//! every knob that matters explicitly:
//! - **no loss**: `enable_safe_overflow(false)` plus `RetryUntilDelivered`; a backpressure
//!   handler sleeps between retries (never spins on 2 cores) and gives up only when the
//!   subscriber process is dead;
//! - **handshake**: a sample sent before the subscriber has connected to a new publisher
//!   is silently dropped, so each publisher takes a numbered slot, announces itself on the
//!   `wake` event with its slot id and sends nothing until the subscriber has called
//!   `update_connections` and answered on the `ready` event with the same id;
//! - **event-driven waits**: publishers notify `wake` every few chunks and before going
//!   idle; the subscriber blocks in `Listener::timed_wait`;
//! - **liveness**: the subscriber holds an exclusive `flock` on a lock file and each
//!   publisher one on its slot file; the kernel drops them when a process dies, so a peer
//!   can tell "slow" from "dead" without heartbeats;
//! - **stale state**: a starting subscriber removes the resources of dead iceoryx2 nodes;
//! - **limits**: 128 publishers, fixed 128 KiB chunks (larger messages are split and
//!   reassembled), static allocation so no segment is ever remapped;
//! - **signals**: `SignalHandlingMode::Disabled`, the application handles Ctrl-C.
//!
//! iceoryx2 ports are `!Send`, so each end owns its ports on a dedicated thread and talks
//! to async code through bounded queues (the bound is part of the backpressure) that move
//! messages in batches, so a busy stream costs a thread wake-up per batch, not per message.
//!
//! Copies (one per side; the consumer may keep a message after its sample is released):
//! the publisher writes into the loaned chunk (`copy`: streaming stores for full chunks on
//! AMD CPUs), the subscriber copies out, or reassembles a chunked message, into recycled
//! buffers (`pool`).

mod copy;
mod frames;
mod liveness;
mod outbox;
mod pool;
mod publisher;
mod reassembly;
mod subscriber;

pub use frames::FrameHeader;
pub use publisher::ShmPublisher;
pub use reassembly::{Accepted, Reassembler};
pub use subscriber::ShmSubscriber;

/// Payload bytes per shared-memory sample; bigger messages travel as several chunks.
pub const CHUNK_BYTES: usize = 128 * 1024;
/// Publishers one subscriber accepts (one per actor, with room for restarts).
pub const MAX_PUBLISHERS: usize = 128;
