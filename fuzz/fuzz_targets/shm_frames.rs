//! The shm uplink's receiving side: frames (header + payload, as a publisher process
//! writes them into shared memory) through the subscriber's reassembly, and each complete
//! message through the buffer server's `BulkMessage` decoding and validation.
//!
//! Input: frames back to back, each `slot u8 | chunk_index u8 | chunk_count u8 |
//! name_len u8 | session u8 | sequence u8 | message_len u16 LE | payload_len u16 LE |
//! payload`; small fields keep the interesting values (0, 1, equal/unequal) reachable,
//! and `chunk_count = 255`, `message_len = 0xffff` map to huge values.
#![no_main]

use headstart_buffer_server::config::ValidationConfig;
use headstart_buffer_server::validate::Validator;
use headstart_proto::v1::BulkMessage;
use headstart_proto::v1::bulk_message::Kind;
use headstart_transport::shm::{Accepted, FrameHeader, Reassembler};
use prost::Message;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let mut reassembler = Reassembler::default();
    let validator = Validator::new(ValidationConfig::default());
    let mut rest = data;
    while rest.len() >= 10 {
        let (head, tail) = rest.split_at(10);
        let payload_len = usize::from(u16::from_le_bytes([head[8], head[9]])).min(tail.len());
        let (payload, tail) = tail.split_at(payload_len);
        rest = tail;
        let wide = |byte: u8, max: u64| if byte == 255 { max } else { u64::from(byte) };
        let message_len = u16::from_le_bytes([head[6], head[7]]);
        let mut header = FrameHeader {
            slot: u32::from(head[0]),
            chunk_index: u32::from(head[1]),
            chunk_count: wide(head[2], u64::from(u32::MAX)) as u32,
            name_len: wide(head[3], u64::from(u32::MAX)) as u32,
            session: u64::from(head[4]),
            sequence: u64::from(head[5]),
            message_len: if message_len == u16::MAX {
                1 << 60
            } else {
                u64::from(message_len)
            },
            ..FrameHeader::default()
        };
        header.name[..4].copy_from_slice(b"fuzz");
        let Accepted::Message(envelope) = reassembler.accept(&header, payload) else {
            continue;
        };
        let Ok(message) = BulkMessage::decode(envelope.payload) else {
            continue;
        };
        match message.kind {
            Some(Kind::Episodes(batch)) => {
                let _ = validator.check_episodes(&batch.episodes);
            }
            Some(Kind::Rollout(chunk)) => {
                let _ = validator.check_rollout(&chunk);
            }
            None => {}
        }
    }
});
