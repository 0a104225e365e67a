//! Transport errors: each says which peer and what happened.

/// What went wrong on a bulk channel.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("bad transport address {address:?}: {reason}")]
    BadAddress { address: String, reason: String },
    #[error("bad publisher name {name:?}: {reason}")]
    BadPublisherName { name: String, reason: String },
    #[error("message of {len} bytes exceeds the transport limit of {limit} bytes")]
    MessageTooLarge { len: usize, limit: usize },
    #[error("no subscriber at {address} ({reason})")]
    NoSubscriber { address: String, reason: String },
    #[error("subscriber at {address} went away: {reason}")]
    SubscriberGone { address: String, reason: String },
    #[error("a subscriber is already running at {address}")]
    SubscriberExists { address: String },
    #[error("all {max} publisher slots of {address} are taken")]
    TooManyPublishers { address: String, max: usize },
    #[error("the subscriber confirmed {confirmed} of {sent} messages")]
    Incomplete { sent: u64, confirmed: u64 },
    #[error("shared memory ({context}): {reason}")]
    Shm { context: String, reason: String },
    #[error("gRPC ({context}): {reason}")]
    Grpc { context: String, reason: String },
    #[error("i/o on {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

impl TransportError {
    pub(crate) fn shm(context: impl Into<String>, reason: impl std::fmt::Debug) -> Self {
        Self::Shm {
            context: context.into(),
            reason: format!("{reason:?}"),
        }
    }
}

/// The largest message either transport carries: `headstart_proto::MAX_MESSAGE_BYTES`, the
/// gRPC limit (a paper-scale Procgen rollout, 16,384 frames of 64x64x3, is ~200 MB in one
/// message). Reassembly never allocates more than this for one message.
pub const MAX_MESSAGE_BYTES: usize = 256 << 20;

/// Publisher names travel in fixed-size headers.
pub(crate) const MAX_PUBLISHER_NAME: usize = 48;

pub(crate) fn validate_publisher_name(name: &str) -> Result<(), TransportError> {
    if name.is_empty() || name.len() > MAX_PUBLISHER_NAME {
        return Err(TransportError::BadPublisherName {
            name: name.to_string(),
            reason: format!("must be 1..={MAX_PUBLISHER_NAME} bytes"),
        });
    }
    Ok(())
}
