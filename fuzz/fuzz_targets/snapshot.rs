//! Snapshot recovery: the buffer server's restart on a data directory whose
//! `demos.snapshot` is the input (first byte even), or (odd) the input as the protobuf
//! body behind a correct header and checksum, so decoding and restoring are reached.
#![no_main]

mod recovery;

use headstart_buffer_server::persist::snapshot;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let dir = recovery::empty_dir();
    let bytes = if mode % 2 == 0 {
        rest.to_vec()
    } else {
        let mut bytes = b"HSDEMOS1".to_vec();
        bytes.extend_from_slice(&(rest.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&crc32fast::hash(rest).to_le_bytes());
        bytes.extend_from_slice(rest);
        bytes
    };
    std::fs::write(dir.join(snapshot::FILE_NAME), bytes).expect("write the snapshot");
    recovery::open(dir);
});
