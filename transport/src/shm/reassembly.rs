//! Turning the frames one subscriber receives back into messages: per publisher slot, the
//! chunks of one message in order, checked against what their header promises. The header
//! is written by another process into shared memory, so every field is untrusted: a bad
//! one drops the frame (or the message it belonged to) with a warning, and nothing here
//! allocates more than [`MAX_MESSAGE_BYTES`] for one message.

use bytes::Bytes;

use super::frames::FrameHeader;
use super::pool::{BufferPool, PoolBuffer};
use super::{CHUNK_BYTES, MAX_PUBLISHERS};
use crate::Envelope;
use crate::error::MAX_MESSAGE_BYTES;

/// Chunks a message of [`MAX_MESSAGE_BYTES`] needs; a header claiming more is corrupt.
const MAX_CHUNKS: u32 = MAX_MESSAGE_BYTES.div_ceil(CHUNK_BYTES) as u32;

/// What one frame amounted to.
#[derive(Debug)]
pub enum Accepted {
    /// The last chunk of a message: the whole message.
    Message(Envelope),
    /// Publisher `slot` closed its session (FIN frame).
    Fin(usize),
    /// A chunk of a message still incomplete.
    Pending,
    /// A frame that cannot be used (bad slot, out of order, sizes that disagree).
    Dropped,
}

/// A message being reassembled from chunks, per publisher slot.
struct Assembly {
    session: u64,
    sequence: u64,
    next_chunk: u32,
    message_len: usize,
    /// Bytes received so far.
    received: usize,
    bytes: PoolBuffer,
}

/// The per-slot reassembly state of one subscriber.
pub struct Reassembler {
    assemblies: Vec<Option<Assembly>>,
    pool: BufferPool,
}

impl Default for Reassembler {
    fn default() -> Self {
        Self {
            assemblies: (0..MAX_PUBLISHERS).map(|_| None).collect(),
            pool: BufferPool::default(),
        }
    }
}

impl Reassembler {
    /// Takes one frame (its header and payload, as received).
    pub fn accept(&mut self, header: &FrameHeader, payload: &[u8]) -> Accepted {
        let slot = header.slot as usize;
        if slot >= MAX_PUBLISHERS {
            tracing::warn!(slot, "shm frame with an invalid slot dropped");
            return Accepted::Dropped;
        }
        if header.chunk_count == 0 {
            self.assemblies[slot] = None;
            return Accepted::Fin(slot);
        }
        let Some(payload) = assemble(&mut self.assemblies[slot], header, payload, &self.pool)
        else {
            return Accepted::Pending;
        };
        let Some(payload) = payload else {
            return Accepted::Dropped;
        };
        let name_len = (header.name_len as usize).min(header.name.len());
        Accepted::Message(Envelope {
            publisher: String::from_utf8_lossy(&header.name[..name_len]).into_owned(),
            session: header.session,
            sequence: header.sequence,
            payload,
        })
    }
}

/// Adds one chunk: `None` while the message is incomplete, `Some(None)` when the frame
/// was dropped, `Some(Some(message))` when it completed one. A chunk that does not continue
/// the slot's current message (a publisher that died mid-message and was replaced) starts over.
fn assemble(
    slot: &mut Option<Assembly>,
    header: &FrameHeader,
    piece: &[u8],
    pool: &BufferPool,
) -> Option<Option<Bytes>> {
    let drop_frame = |slot: &mut Option<Assembly>, why: &str| {
        *slot = None;
        tracing::warn!(
            slot = header.slot,
            chunk_index = header.chunk_index,
            chunk_count = header.chunk_count,
            message_len = header.message_len,
            piece = piece.len(),
            "shm frame dropped: {why}"
        );
        Some(None)
    };
    if header.chunk_count > MAX_CHUNKS || header.message_len > MAX_MESSAGE_BYTES as u64 {
        return drop_frame(slot, "its header claims a message over the size limit");
    }
    if piece.len() > CHUNK_BYTES {
        return drop_frame(slot, "chunk larger than a sample");
    }
    let message_len = header.message_len as usize;
    if header.chunk_count == 1 {
        *slot = None;
        if piece.len() != message_len {
            return drop_frame(
                slot,
                "a one-chunk message whose length disagrees with its header",
            );
        }
        return Some(Some(pool.copy(piece)));
    }
    let continues = matches!(slot, Some(a) if a.session == header.session && a.sequence == header.sequence && a.next_chunk == header.chunk_index && a.message_len == message_len);
    if !continues {
        if header.chunk_index != 0 {
            return drop_frame(slot, "chunk out of order");
        }
        *slot = Some(Assembly {
            session: header.session,
            sequence: header.sequence,
            next_chunk: 0,
            message_len,
            received: 0,
            // Bounded by the size limit checked above.
            bytes: pool.take(message_len),
        });
    }
    let assembly = slot.as_mut().expect("set above");
    if assembly.received + piece.len() > message_len {
        return drop_frame(slot, "chunks longer than the message");
    }
    assembly.bytes.extend_from_slice(piece);
    assembly.received += piece.len();
    assembly.next_chunk += 1;
    if assembly.next_chunk == header.chunk_count {
        if assembly.received != message_len {
            return drop_frame(slot, "chunks shorter than the message");
        }
        return Some(slot.take().map(|a| a.bytes.freeze()));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(chunk_index: u32, chunk_count: u32, message_len: u64) -> FrameHeader {
        FrameHeader {
            slot: 3,
            chunk_index,
            chunk_count,
            session: 9,
            sequence: 1,
            message_len,
            ..FrameHeader::default()
        }
    }

    fn message(accepted: Accepted) -> Vec<u8> {
        match accepted {
            Accepted::Message(envelope) => envelope.payload.to_vec(),
            other => panic!("expected a message, got {other:?}"),
        }
    }

    #[test]
    fn chunks_in_order_make_the_message() {
        let mut r = Reassembler::default();
        assert!(matches!(
            r.accept(&header(0, 2, 5), b"abc"),
            Accepted::Pending
        ));
        assert_eq!(message(r.accept(&header(1, 2, 5), b"de")), b"abcde");
        assert_eq!(message(r.accept(&header(0, 1, 2), b"xy")), b"xy");
        assert!(matches!(r.accept(&header(0, 0, 0), b""), Accepted::Fin(3)));
    }

    /// The subscriber used to reserve `min(message_len, chunk_count * CHUNK_BYTES)` bytes:
    /// with `chunk_count = u32::MAX` that is 512 TiB, an abort on the first chunk.
    #[test]
    fn a_header_claiming_a_huge_message_is_dropped_before_allocating() {
        let mut r = Reassembler::default();
        for (count, len) in [(u32::MAX, 1 << 60), (2, 1 << 60), (u32::MAX, 10)] {
            assert!(matches!(
                r.accept(&header(0, count, len), b"abc"),
                Accepted::Dropped
            ));
        }
    }

    #[test]
    fn sizes_that_disagree_with_the_header_are_dropped() {
        let mut r = Reassembler::default();
        // One chunk shorter than its header says.
        assert!(matches!(
            r.accept(&header(0, 1, 4), b"abc"),
            Accepted::Dropped
        ));
        // Chunks overrunning the message, then ending short of it.
        assert!(matches!(
            r.accept(&header(0, 2, 3), b"abcd"),
            Accepted::Dropped
        ));
        assert!(matches!(
            r.accept(&header(0, 2, 9), b"abc"),
            Accepted::Pending
        ));
        assert!(matches!(
            r.accept(&header(1, 2, 9), b"de"),
            Accepted::Dropped
        ));
        // Out of order, and a bad slot.
        assert!(matches!(
            r.accept(&header(1, 2, 9), b"de"),
            Accepted::Dropped
        ));
        let bad_slot = FrameHeader {
            slot: MAX_PUBLISHERS as u32,
            ..header(0, 1, 0)
        };
        assert!(matches!(r.accept(&bad_slot, b""), Accepted::Dropped));
    }
}
