//! Every way a dataset file can be bad gives a typed error that names the file and the
//! problem. Malformed files are built with the independent `safetensors` crate (or by
//! damaging a good file), so the checks do not rely on our own writer.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use headstart_proto::dataset::{
    DatasetError, DatasetMetadata, DatasetReader, DatasetSource, DatasetWriter, EpisodeRef,
};
use safetensors::tensor::TensorView;

fn temp_path(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dataset_errors");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn metadata() -> DatasetMetadata {
    DatasetMetadata {
        env_id: "MiniGrid-Empty-5x5-v0".to_owned(),
        rng_backend: "numpy".to_owned(),
        action_order: "upstream".to_owned(),
        obs_shape: vec![7, 7, 3],
        num_actions: 7,
        source: DatasetSource::Random,
        source_detail: String::new(),
    }
}

/// A valid two-episode dataset (lengths 2 and 3) written by our writer.
fn good_file(name: &str) -> PathBuf {
    let path = temp_path(name);
    let mut writer = DatasetWriter::create(&path, metadata()).unwrap();
    for (seed, len) in [(5u64, 2usize), (6, 3)] {
        let obs = vec![1u8; len * 147];
        let actions = vec![2u8; len];
        let mut rewards = vec![0.0f32; len];
        rewards[len - 1] = 0.75;
        writer
            .write_episode(EpisodeRef {
                level_seed: seed,
                obs: &obs,
                actions: &actions,
                rewards: &rewards,
            })
            .unwrap();
    }
    writer.finish().unwrap();
    path
}

/// The columns of a consistent 2-episode, 5-step dataset, as raw little-endian bytes.
struct Columns {
    obs: (Vec<usize>, Vec<u8>),
    actions: Vec<u8>,
    rewards: Vec<f32>,
    lengths: Vec<u32>,
    seeds: Vec<u64>,
    returns: Vec<f32>,
    meta: HashMap<String, String>,
}

impl Columns {
    fn consistent() -> Self {
        Columns {
            obs: (vec![5, 7, 7, 3], vec![1; 5 * 147]),
            actions: vec![0, 1, 2, 3, 4],
            rewards: vec![0.0, 0.5, 0.0, 0.0, 0.25],
            lengths: vec![2, 3],
            seeds: vec![10, 11],
            returns: vec![0.5, 0.25],
            meta: metadata().to_map().into_iter().collect(),
        }
    }

    fn write(&self, name: &str) -> PathBuf {
        fn bytes<T: Copy, const N: usize>(values: &[T], f: fn(T) -> [u8; N]) -> Vec<u8> {
            values.iter().flat_map(|&v| f(v)).collect()
        }
        let rewards = bytes(&self.rewards, f32::to_le_bytes);
        let lengths = bytes(&self.lengths, u32::to_le_bytes);
        let seeds = bytes(&self.seeds, u64::to_le_bytes);
        let returns = bytes(&self.returns, f32::to_le_bytes);
        use safetensors::Dtype;
        let views = vec![
            (
                "obs",
                TensorView::new(Dtype::U8, self.obs.0.clone(), &self.obs.1).unwrap(),
            ),
            (
                "actions",
                TensorView::new(Dtype::U8, vec![self.actions.len()], &self.actions).unwrap(),
            ),
            (
                "rewards",
                TensorView::new(Dtype::F32, vec![self.rewards.len()], &rewards).unwrap(),
            ),
            (
                "episode_lengths",
                TensorView::new(Dtype::U32, vec![self.lengths.len()], &lengths).unwrap(),
            ),
            (
                "level_seeds",
                TensorView::new(Dtype::U64, vec![self.seeds.len()], &seeds).unwrap(),
            ),
            (
                "returns",
                TensorView::new(Dtype::F32, vec![self.returns.len()], &returns).unwrap(),
            ),
        ];
        let path = temp_path(name);
        safetensors::serialize_to_file(views, Some(self.meta.clone()), &path).unwrap();
        path
    }
}

/// Opens `path`, expecting an error whose message names the file and contains `needle`.
fn open_error(path: &Path, needle: &str) -> DatasetError {
    let error = match DatasetReader::open(path) {
        Ok(_) => panic!(
            "{} opened although it should be rejected ({needle})",
            path.display()
        ),
        Err(error) => error,
    };
    let message = error.to_string();
    assert!(
        message.contains(&path.display().to_string()),
        "message does not name the file: {message}"
    );
    assert!(
        message.contains(needle),
        "expected {needle:?} in: {message}"
    );
    error
}

#[test]
fn consistent_crafted_file_opens() {
    // Guards the fixtures below: the undamaged crafted file must be accepted.
    let reader =
        DatasetReader::open(Columns::consistent().write("crafted_ok.safetensors")).unwrap();
    assert_eq!(reader.episode_lengths(), &[2, 3]);
}

#[test]
fn missing_file() {
    let error = open_error(&temp_path("no_such_file.safetensors"), "No such file");
    assert!(matches!(error, DatasetError::Io { .. }));
}

#[test]
fn truncated_data() {
    let path = good_file("truncated.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
    let error = open_error(&path, "file is truncated: header declares");
    assert!(matches!(error, DatasetError::Truncated { .. }));
}

#[test]
fn truncated_inside_header() {
    let path = good_file("truncated_header.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..40]).unwrap();
    assert!(matches!(
        open_error(&path, "file is truncated: header needs"),
        DatasetError::Truncated { .. }
    ));
}

#[test]
fn shorter_than_length_field() {
    let path = temp_path("tiny.safetensors");
    std::fs::write(&path, b"abc").unwrap();
    assert!(matches!(
        open_error(&path, "too short for the 8-byte header length"),
        DatasetError::Truncated { .. }
    ));
}

#[test]
fn not_a_safetensors_file() {
    let path = temp_path("text.safetensors");
    std::fs::write(&path, b"this is a text file, not a dataset at all").unwrap();
    assert!(matches!(
        open_error(&path, "exceeds the"),
        DatasetError::BadHeader { .. }
    ));
}

#[test]
fn corrupt_header_json() {
    let path = good_file("corrupt_header.safetensors");
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[8] = b'#';
    std::fs::write(&path, &bytes).unwrap();
    assert!(matches!(
        open_error(&path, "header is not JSON"),
        DatasetError::BadHeader { .. }
    ));
}

#[test]
fn trailing_bytes_after_last_tensor() {
    let path = good_file("trailing.safetensors");
    let mut bytes = std::fs::read(&path).unwrap();
    bytes.extend_from_slice(&[0; 3]);
    std::fs::write(&path, &bytes).unwrap();
    assert!(matches!(
        open_error(&path, "3 bytes after the last tensor"),
        DatasetError::Inconsistent { .. }
    ));
}

#[test]
fn lengths_not_summing_to_steps() {
    let mut columns = Columns::consistent();
    columns.lengths = vec![2, 2];
    let path = columns.write("bad_lengths.safetensors");
    assert!(matches!(
        open_error(
            &path,
            "episode_lengths sum to 4 but the dataset has 5 steps"
        ),
        DatasetError::Inconsistent { .. }
    ));
}

#[test]
fn zero_length_episode() {
    let mut columns = Columns::consistent();
    columns.lengths = vec![0, 5];
    let path = columns.write("zero_length.safetensors");
    open_error(&path, "episode 0 has length 0");
}

#[test]
fn obs_shape_mismatch() {
    let mut columns = Columns::consistent();
    columns.obs = (vec![5, 7, 7, 1], vec![1; 5 * 49]);
    columns.obs.1.resize(5 * 49, 1);
    let path = columns.write("bad_obs_shape.safetensors");
    let error = open_error(
        &path,
        "tensor \"obs\": shape [5, 7, 7, 1] does not match 5 steps and obs_shape [7, 7, 3]",
    );
    assert!(matches!(error, DatasetError::BadTensor { .. }));
}

#[test]
fn per_episode_column_with_wrong_count() {
    let mut columns = Columns::consistent();
    columns.seeds = vec![10, 11, 12];
    let path = columns.write("bad_seed_count.safetensors");
    open_error(
        &path,
        "tensor \"level_seeds\": shape [3] does not match 2 episodes",
    );
}

#[test]
fn per_step_column_with_wrong_count() {
    let mut columns = Columns::consistent();
    columns.actions = vec![0, 1, 2, 3];
    let path = columns.write("bad_action_count.safetensors");
    open_error(
        &path,
        "tensor \"actions\": shape [4] does not match 5 steps",
    );
}

#[test]
fn unknown_format_version() {
    let mut columns = Columns::consistent();
    columns
        .meta
        .insert("format_version".to_owned(), "2".to_owned());
    let path = columns.write("version2.safetensors");
    let error = open_error(
        &path,
        "unsupported dataset format version \"2\" (this build reads version 1)",
    );
    assert!(matches!(error, DatasetError::UnsupportedVersion { .. }));
}

#[test]
fn not_a_dataset_format() {
    let mut columns = Columns::consistent();
    columns
        .meta
        .insert("format".to_owned(), "something-else".to_owned());
    let path = columns.write("other_format.safetensors");
    assert!(matches!(
        open_error(&path, "format is \"something-else\""),
        DatasetError::BadMetadata { .. }
    ));
}

#[test]
fn missing_metadata_key() {
    let mut columns = Columns::consistent();
    columns.meta.remove("env_id");
    let path = columns.write("no_env_id.safetensors");
    open_error(&path, "missing key \"env_id\"");
}

#[test]
fn unknown_source() {
    let mut columns = Columns::consistent();
    columns
        .meta
        .insert("source".to_owned(), "dreamed".to_owned());
    let path = columns.write("bad_source.safetensors");
    open_error(&path, "unknown source \"dreamed\"");
}

#[test]
fn returns_disagree_with_rewards() {
    let mut columns = Columns::consistent();
    columns.returns = vec![0.5, 0.9];
    let path = columns.write("bad_returns.safetensors");
    open_error(
        &path,
        "episode 1: stored return 0.9 but its rewards sum to 0.25",
    );
}

#[test]
fn action_out_of_range() {
    let mut columns = Columns::consistent();
    columns.actions[3] = 9;
    let path = columns.write("bad_action.safetensors");
    open_error(&path, "action 9 at step 3 is not below num_actions 7");
}

#[test]
fn wrong_dtype() {
    let mut columns = Columns::consistent();
    let path = temp_path("wrong_dtype.safetensors");
    // Store rewards as U32 bits instead of F32: same size, wrong type.
    columns.rewards = vec![0.0; 5];
    let good = columns.write("wrong_dtype_base.safetensors");
    let bytes = std::fs::read(good).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(bytes[8..8 + header_len].to_vec()).unwrap();
    let damaged = header.replacen(
        "\"rewards\":{\"dtype\":\"F32\"",
        "\"rewards\":{\"dtype\":\"U32\"",
        1,
    );
    assert_ne!(
        header, damaged,
        "the header layout changed; update this test"
    );
    let mut out = bytes[..8].to_vec();
    out.extend_from_slice(damaged.as_bytes());
    out.extend_from_slice(&bytes[8 + header_len..]);
    std::fs::write(&path, out).unwrap();
    assert!(matches!(
        open_error(&path, "tensor \"rewards\": dtype is U32, expected F32"),
        DatasetError::BadTensor { .. }
    ));
}

#[test]
fn missing_column() {
    let path = temp_path("missing_column.safetensors");
    let meta: HashMap<String, String> = metadata().to_map().into_iter().collect();
    let actions = [0u8; 2];
    let views = vec![(
        "actions",
        TensorView::new(safetensors::Dtype::U8, vec![2], &actions).unwrap(),
    )];
    safetensors::serialize_to_file(views, Some(meta), &path).unwrap();
    open_error(&path, "tensor \"obs\": is missing");
}

#[test]
fn extra_column() {
    let columns = Columns::consistent();
    let path = columns.write("extra_base.safetensors");
    // Rebuild with one more tensor via the crate.
    let bytes = std::fs::read(&path).unwrap();
    let parsed = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut views: Vec<(String, TensorView)> = parsed.tensors();
    let extra = [7u8; 2];
    views.push((
        "value_estimates".to_owned(),
        TensorView::new(safetensors::Dtype::U8, vec![2], &extra).unwrap(),
    ));
    let out = temp_path("extra_column.safetensors");
    safetensors::serialize_to_file(views, Some(columns.meta.clone()), &out).unwrap();
    open_error(&out, "tensor \"value_estimates\": is not a dataset column");
}

#[test]
fn episode_index_out_of_range() {
    let path = good_file("range.safetensors");
    let mut reader = DatasetReader::open(&path).unwrap();
    let message = reader.read_episode(2).unwrap_err().to_string();
    assert!(
        message.contains("episode index 2 is out of range (the dataset has 2 episodes)"),
        "{message}"
    );
}
