//! The NPY parser and the paper ranking-buffer import behind `demos import-npy`.
#![no_main]

use std::path::Path;

use headstart_proto::dataset::npy::parse_f64_matrix;
use headstart_proto::dataset::paper_buffer::paper_buffer_from_matrix;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.npy");
    if let Ok(matrix) = parse_f64_matrix(path, data) {
        let _ = paper_buffer_from_matrix(path, &matrix);
    }
});
