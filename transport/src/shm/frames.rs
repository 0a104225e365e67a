//! The iceoryx2 services one shm channel uses, built by one function per service so the
//! creator and every opener agree on their limits.

use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::{CHUNK_BYTES, MAX_PUBLISHERS};
use crate::TransportError;
use crate::error::MAX_PUBLISHER_NAME;

/// Wake event ids (publisher -> subscriber): data was sent.
pub const WAKE_DATA: usize = 0;
/// Wake event `HELLO_BASE + slot`: publisher `slot` exists and waits for the subscriber to connect.
pub const HELLO_BASE: usize = 1;
/// Ready event `HELLO_BASE + slot` answers a hello; `FIN_ACK_BASE + slot` confirms that
/// everything up to the publisher's FIN frame was handed to the consumer.
pub const FIN_ACK_BASE: usize = HELLO_BASE + MAX_PUBLISHERS;
const MAX_EVENT_ID: usize = FIN_ACK_BASE + MAX_PUBLISHERS;

/// Samples buffered per publisher at the subscriber before backpressure applies.
pub const SUBSCRIBER_BUFFER: usize = 16;
/// A restarted subscriber may briefly coexist with the port of its dead predecessor.
const MAX_SUBSCRIBERS: usize = 2;
/// Ports of every publisher and the subscriber, each on its own node, plus headroom.
const MAX_NODES: usize = MAX_PUBLISHERS + 8;

/// Fixed-size header in front of every chunk.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct FrameHeader {
    /// The publisher's slot (0..MAX_PUBLISHERS).
    pub slot: u32,
    /// Which piece of the message this is.
    pub chunk_index: u32,
    /// Pieces in the message; 0 marks the FIN frame that closes a session.
    pub chunk_count: u32,
    /// Bytes used in `name`.
    pub name_len: u32,
    /// Random per publisher connection.
    pub session: u64,
    /// Message number within the session (for FIN: the number of messages sent).
    pub sequence: u64,
    /// Length of the whole message.
    pub message_len: u64,
    /// The publisher's name.
    pub name: [u8; MAX_PUBLISHER_NAME],
}

// iceoryx2 initialises the header of a loaned sample with `Default` (arrays over 32
// elements have no derived `Default`, hence by hand).
impl Default for FrameHeader {
    fn default() -> Self {
        Self {
            slot: 0,
            chunk_index: 0,
            chunk_count: 0,
            name_len: 0,
            session: 0,
            sequence: 0,
            message_len: 0,
            name: [0; MAX_PUBLISHER_NAME],
        }
    }
}

pub type FramesService = publish_subscribe::PortFactory<ipc::Service, [u8], FrameHeader>;
pub type FramePublisher = Publisher<ipc::Service, [u8], FrameHeader>;

fn service_name(channel: &str, part: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(&format!("headstart/{channel}/{part}"))
        .map_err(|e| TransportError::shm("service name", e))
}

/// A node per port-owning thread; signals stay with the application.
pub fn node(role: &str) -> Result<Node<ipc::Service>, TransportError> {
    set_log_level_from_env_or(LogLevel::Error);
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| TransportError::shm(format!("creating the {role} node"), e))
}

/// The frames service: lossless, 128 publishers, chunked `[u8]` payloads.
pub fn frames(
    node: &Node<ipc::Service>,
    channel: &str,
    create: bool,
) -> Result<FramesService, TransportError> {
    let builder = node
        .service_builder(&service_name(channel, "frames")?)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeader>()
        .enable_safe_overflow(false)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES);
    let result = if create {
        builder.open_or_create().map_err(|e| format!("{e:?}"))
    } else {
        builder.open().map_err(|e| format!("{e:?}"))
    };
    result.map_err(|e| TransportError::shm(format!("opening shm://{channel} frames"), e))
}

/// The `wake` (publishers -> subscriber) or `ready` (subscriber -> publishers) event service.
pub fn event(
    node: &Node<ipc::Service>,
    channel: &str,
    part: &str,
    create: bool,
) -> Result<event::PortFactory<ipc::Service>, TransportError> {
    let builder = node
        .service_builder(&service_name(channel, part)?)
        .event()
        .event_id_max_value(MAX_EVENT_ID)
        .max_notifiers(MAX_NODES)
        .max_listeners(MAX_NODES)
        .max_nodes(MAX_NODES);
    let result = if create {
        builder.open_or_create().map_err(|e| format!("{e:?}"))
    } else {
        builder.open().map_err(|e| format!("{e:?}"))
    };
    result.map_err(|e| TransportError::shm(format!("opening shm://{channel} {part} event"), e))
}

/// The chunk size of the publisher's static data segment.
pub fn chunk_bytes() -> usize {
    CHUNK_BYTES
}
