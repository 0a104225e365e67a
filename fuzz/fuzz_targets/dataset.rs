//! The dataset reader (`DatasetReader`, docs/datasets.md): open and validate, then read
//! every observation the way BC and `demos verify` do.
#![no_main]

use std::io::Cursor;

use headstart_proto::dataset::DatasetReader;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(mut reader) =
        DatasetReader::from_reader("fuzz.safetensors", Cursor::new(data), data.len() as u64)
    else {
        return;
    };
    let _ = reader.read_all_obs();
    let _ = reader.one_per_level(2);
    for episode in reader.episodes() {
        let _ = episode;
    }
});
