//! WAL recovery: the buffer server's restart on a data directory whose `demos.wal` is the
//! input (first byte even), or (odd) holds records the log's own writer framed from the
//! input, so the checksums are right and replay itself is reached: records are
//! `kind u8 | payload_len u16 LE | payload`.
#![no_main]

mod recovery;

use headstart_buffer_server::persist::wal::{self, RecordKind, Wal};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let dir = recovery::empty_dir();
    if mode % 2 == 0 {
        std::fs::write(dir.join(wal::FILE_NAME), rest).expect("write the log");
    } else {
        let (mut log, _) = Wal::open(dir).expect("open an empty log");
        let mut rest = rest;
        let mut seq = 0;
        while rest.len() >= 3 {
            let kind = match rest[0] % 4 {
                0 => RecordKind::Demos,
                1 => RecordKind::Episodes,
                2 => RecordKind::StagedEpisodes,
                _ => RecordKind::Commit,
            };
            let len = usize::from(u16::from_le_bytes([rest[1], rest[2]])).min(rest.len() - 3);
            log.append_unsynced(kind, seq, &rest[3..3 + len])
                .expect("append");
            rest = &rest[3 + len..];
            seq += 1;
        }
    }
    recovery::open(dir);
});
