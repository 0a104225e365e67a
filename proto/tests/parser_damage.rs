//! Damaged datasets and `.npy` buffers (truncated at many lengths, bit flips, random
//! bytes, a 2^60 length field) are refused with an error naming the file, never a panic
//! or a huge allocation. The same inputs seed the fuzz targets (`fuzz/`, docs/BENCHMARKS.md).

#[path = "../../tests/support/mutate.rs"]
mod mutate;

use std::io::Cursor;
use std::path::{Path, PathBuf};

use headstart_proto::dataset::npy::{F64Matrix, parse_f64_matrix, write_f64_matrix};
use headstart_proto::dataset::paper_buffer::{PAPER_COLUMNS, paper_buffer_from_matrix};
use headstart_proto::dataset::{
    DatasetMetadata, DatasetReader, DatasetSource, DatasetWriter, EpisodeRef,
};

#[global_allocator]
static ALLOC: mutate::CappedAlloc = mutate::CappedAlloc;

/// A fresh path per call: the tests run in parallel threads, and two writers of one
/// file read each other's half-written bytes.
fn temp_path(name: &str) -> PathBuf {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("parser_damage")
        .join(format!("{}-{call}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A small valid dataset (2 episodes, 2x2x1 observations), as file bytes.
fn dataset_bytes() -> Vec<u8> {
    let path = temp_path("good.safetensors");
    let metadata = DatasetMetadata {
        env_id: "MiniGrid-Empty-5x5-v0".to_owned(),
        rng_backend: "numpy".to_owned(),
        action_order: "upstream".to_owned(),
        obs_shape: vec![2, 2, 1],
        num_actions: 7,
        source: DatasetSource::Random,
        source_detail: String::new(),
    };
    let mut writer = DatasetWriter::create(&path, metadata).unwrap();
    for (seed, len) in [(5u64, 2usize), (6, 3)] {
        let mut rewards = vec![0.0f32; len];
        rewards[len - 1] = 0.5;
        writer
            .write_episode(EpisodeRef {
                level_seed: seed,
                obs: &vec![1u8; len * 4],
                actions: &vec![2u8; len],
                rewards: &rewards,
            })
            .unwrap();
    }
    writer.finish().unwrap();
    std::fs::read(&path).unwrap()
}

/// A valid paper buffer: one 2-step episode (307 float64 columns per row).
fn npy_bytes() -> Vec<u8> {
    let mut values = vec![0.0f64; 2 * PAPER_COLUMNS];
    for (step, row) in values.chunks_mut(PAPER_COLUMNS).enumerate() {
        row[147] = 1.0; // action
        row[148] = if step == 1 { 1.0 } else { 0.0 }; // reward
        row[296] = step as f64; // done on the last step
        row[297] = 3.0; // episode index
        row[298] = 1.0; // return
        row[300] = step as f64; // step order
        row[304] = 11.0; // level
    }
    let path = temp_path("good.npy");
    let matrix = F64Matrix {
        rows: 2,
        cols: PAPER_COLUMNS,
        values,
    };
    write_f64_matrix(&path, &matrix).unwrap();
    std::fs::read(&path).unwrap()
}

fn open(bytes: &[u8]) -> Result<(), String> {
    let mut reader = DatasetReader::from_reader(
        "damaged.safetensors",
        Cursor::new(bytes),
        bytes.len() as u64,
    )
    .map_err(|e| e.to_string())?;
    reader.read_all_obs().map_err(|e| e.to_string())?;
    for episode in reader.episodes() {
        episode.map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[test]
fn damaged_datasets_are_refused_with_the_file_named() {
    let valid = dataset_bytes();
    open(&valid).unwrap();
    let mut refused = 0;
    for bytes in mutate::mutants(&valid, 1, 3000) {
        if let Err(message) = open(&bytes) {
            assert!(message.starts_with("damaged.safetensors: "), "{message}");
            refused += 1;
        }
    }
    assert!(refused > 1000, "only {refused} refused");
}

#[test]
fn damaged_npy_buffers_are_refused_with_the_file_named() {
    let valid = npy_bytes();
    let path = Path::new("damaged.npy");
    let matrix = parse_f64_matrix(path, &valid).unwrap();
    assert_eq!(
        paper_buffer_from_matrix(path, &matrix)
            .unwrap()
            .episodes
            .len(),
        1
    );
    for bytes in mutate::mutants(&valid, 2, 3000) {
        let result =
            parse_f64_matrix(path, &bytes).and_then(|m| paper_buffer_from_matrix(path, &m));
        if let Err(error) = result {
            assert!(error.to_string().starts_with("damaged.npy: "), "{error}");
        }
    }
}

/// An obs_shape whose product overflows must be refused with the metadata, before
/// `obs_len()` multiplies it (with no steps every tensor size would check out).
#[test]
fn an_obs_shape_that_overflows_is_refused() {
    let valid = dataset_bytes();
    let header_len = u64::from_le_bytes(valid[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(valid[8..8 + header_len].to_vec()).unwrap();
    let shape = format!("[{0},{0},{0}]", 1u64 << 40);
    let bigger = header.replacen(
        r#""obs_shape":"[2,2,1]""#,
        &format!(r#""obs_shape":"{shape}""#),
        1,
    );
    assert_ne!(bigger, header, "the header holds obs_shape");
    // Keep the header's length: take the extra bytes out of its space padding.
    let extra = bigger.len() - header.len();
    let trimmed = bigger.trim_end();
    assert!(bigger.len() - trimmed.len() >= extra, "padding left");
    let mut bytes = valid[..8].to_vec();
    bytes.extend_from_slice(format!("{trimmed:<header_len$}").as_bytes());
    bytes.extend_from_slice(&valid[8 + header_len..]);
    assert_eq!(bytes.len(), valid.len());
    let message = open(&bytes).unwrap_err();
    assert!(message.contains("address space"), "{message}");
}

/// Writes the fuzz targets' seeds (`fuzz/corpus/<target>/seed-*`).
#[test]
#[ignore = "run by hand to refresh the fuzz seeds"]
fn write_fuzz_seeds() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus");
    for (target, bytes) in [("dataset", dataset_bytes()), ("npy", npy_bytes())] {
        std::fs::create_dir_all(corpus.join(target)).unwrap();
        std::fs::write(corpus.join(target).join("seed-valid"), bytes).unwrap();
    }
}
