//! The paper's `.npy` ranking buffers: NPY parsing, episode regrouping by step order,
//! partial episodes, every bad-file case, and export -> import round trip.

use std::path::{Path, PathBuf};

use headstart_proto::dataset::npy::{F64Matrix, parse_f64_matrix, write_f64_matrix};
use headstart_proto::dataset::paper_buffer::{
    PAPER_COLUMNS, export_paper_buffer, read_paper_buffer,
};
use headstart_proto::dataset::{
    DatasetError, DatasetMetadata, DatasetReader, DatasetSource, DatasetWriter, EpisodeRef,
};

fn temp_path(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dataset_paper_npy");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A row as the paper's collector writes it (docs/METHOD.md section 4).
fn row(episode: u64, step: usize, len: usize, level: u64, ret: f64) -> [f64; PAPER_COLUMNS] {
    let mut r = [0.0; PAPER_COLUMNS];
    for (i, v) in r[..147].iter_mut().enumerate() {
        *v = ((i + step * 3 + episode as usize) % 11) as f64;
    }
    r[147] = ((step + episode as usize) % 7) as f64;
    r[148] = if step + 1 == len { ret } else { 0.0 };
    r[296] = if step + 1 == len { 1.0 } else { 0.0 };
    r[297] = episode as f64;
    r[298] = ret;
    r[300] = step as f64;
    r[304] = level as f64;
    r
}

fn matrix(rows: &[[f64; PAPER_COLUMNS]]) -> F64Matrix {
    F64Matrix {
        rows: rows.len(),
        cols: PAPER_COLUMNS,
        values: rows.iter().flatten().copied().collect(),
    }
}

/// Two complete episodes (63057: 4 steps on level 29, 63100: 2 steps on level 7) whose rows
/// are interleaved out of time order, plus episode 70000 of which only steps 1 and 2 survived.
fn shuffled_buffer() -> Vec<[f64; PAPER_COLUMNS]> {
    vec![
        row(63100, 1, 2, 7, 0.9),
        row(63057, 2, 4, 29, 0.5),
        row(70000, 2, 9, 3, 0.2),
        row(63057, 0, 4, 29, 0.5),
        row(63100, 0, 2, 7, 0.9),
        row(63057, 3, 4, 29, 0.5),
        row(70000, 1, 9, 3, 0.2),
        row(63057, 1, 4, 29, 0.5),
    ]
}

#[test]
fn regroups_rows_by_episode_in_step_order() {
    let path = temp_path("shuffled.npy");
    write_f64_matrix(&path, &matrix(&shuffled_buffer())).unwrap();
    let buffer = read_paper_buffer(&path).unwrap();
    assert_eq!(buffer.rows, 8);
    assert_eq!(buffer.episodes.len(), 2);
    let first = &buffer.episodes[0];
    assert_eq!(
        (first.episode_idx, first.level_seed, first.stored_return),
        (63057, 29, 0.5)
    );
    assert_eq!(
        first.actions,
        [0, 1, 2, 3]
            .iter()
            .map(|s| ((s + 63057) % 7) as u8)
            .collect::<Vec<_>>()
    );
    for step in 0..4 {
        let expected: Vec<u8> = row(63057, step, 4, 29, 0.5)[..147]
            .iter()
            .map(|&v| v as u8)
            .collect();
        assert_eq!(
            &first.obs[step * 147..(step + 1) * 147],
            &expected[..],
            "step {step}"
        );
    }
    assert_eq!(first.rewards, vec![0.0, 0.0, 0.0, 0.5]);
    assert_eq!(buffer.episodes[1].episode_idx, 63100);
    assert_eq!(buffer.partial.len(), 1);
    assert_eq!(buffer.partial[0].episode_idx, 70000);
    assert!(
        buffer.partial[0].reason.contains("orders 1..=2"),
        "{}",
        buffer.partial[0].reason
    );
}

#[test]
fn reads_npy_written_by_numpy_layout() {
    // A header exactly as numpy 1.x/2.x writes it for np.save(f, np.zeros((2, 307))).
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    let mut header = "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 307), }".to_owned();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for i in 0..2 * 307 {
        bytes.extend_from_slice(&(i as f64).to_le_bytes());
    }
    let m = parse_f64_matrix(Path::new("numpy.npy"), &bytes).unwrap();
    assert_eq!((m.rows, m.cols), (2, 307));
    assert_eq!(m.row(1)[0], 307.0);
}

fn npy_error(name: &str, bytes: &[u8], needle: &str) -> DatasetError {
    let path = temp_path(name);
    std::fs::write(&path, bytes).unwrap();
    let error = read_paper_buffer(&path).unwrap_err();
    let message = error.to_string();
    assert!(
        message.contains(&path.display().to_string()),
        "does not name the file: {message}"
    );
    assert!(
        message.contains(needle),
        "expected {needle:?} in: {message}"
    );
    error
}

fn npy_bytes(header: &str, data_bytes: usize) -> Vec<u8> {
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend(std::iter::repeat_n(0u8, data_bytes));
    bytes
}

#[test]
fn rejects_bad_npy_files() {
    npy_error(
        "not_npy.npy",
        b"PK\x03\x04 a zip file",
        "missing the \\x93NUMPY magic",
    );
    let pickle = npy_bytes(
        "{'descr': '|O', 'fortran_order': False, 'shape': (2,), }\n",
        16,
    );
    npy_error("pickle.npy", &pickle, "pickle, which is never executed");
    let f4 = npy_bytes(
        "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 307), }\n",
        307 * 4,
    );
    npy_error(
        "float32.npy",
        &f4,
        "dtype \"<f4\" is not little-endian float64",
    );
    let fortran = npy_bytes(
        "{'descr': '<f8', 'fortran_order': True, 'shape': (1, 307), }\n",
        307 * 8,
    );
    npy_error("fortran.npy", &fortran, "Fortran-order");
    let one_d = npy_bytes(
        "{'descr': '<f8', 'fortran_order': False, 'shape': (307,), }\n",
        307 * 8,
    );
    npy_error("one_d.npy", &one_d, "shape [307] is not 2-D");
    let short = npy_bytes(
        "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 307), }\n",
        307 * 8,
    );
    let error = npy_error(
        "short.npy",
        &short,
        "shape (2, 307) needs 4912 data bytes, the file holds 2456",
    );
    assert!(matches!(error, DatasetError::Truncated { .. }));
    let garbled = npy_bytes(
        "{'descr': '<f8', 'fortran_order': maybe, 'shape': (1, 307), }\n",
        307 * 8,
    );
    npy_error("garbled.npy", &garbled, "expected True or False");
    let mut version = npy_bytes(
        "{'descr': '<f8', 'fortran_order': False, 'shape': (1, 307), }\n",
        307 * 8,
    );
    version[6] = 9;
    npy_error("version9.npy", &version, "unsupported NPY version 9.0");
    let mut cut = npy_bytes(
        "{'descr': '<f8', 'fortran_order': False, 'shape': (1, 307), }\n",
        0,
    );
    cut.truncate(30);
    npy_error("cut_header.npy", &cut, "NPY header needs");
}

#[test]
fn rejects_bad_paper_rows() {
    let write = |name: &str, rows: &[[f64; PAPER_COLUMNS]]| {
        let path = temp_path(name);
        write_f64_matrix(&path, &matrix(rows)).unwrap();
        path
    };
    let expect = |path: PathBuf, needle: &str| {
        let message = read_paper_buffer(&path).unwrap_err().to_string();
        assert!(
            message.contains(&path.display().to_string()) && message.contains(needle),
            "{message}"
        );
    };
    let narrow = temp_path("narrow.npy");
    write_f64_matrix(
        &narrow,
        &F64Matrix {
            rows: 1,
            cols: 300,
            values: vec![0.0; 300],
        },
    )
    .unwrap();
    expect(narrow, "rows have 300 columns, expected 307");

    let mut bad_obs = vec![row(1, 0, 1, 0, 0.5)];
    bad_obs[0][20] = 2.5;
    expect(
        write("bad_obs.npy", &bad_obs),
        "observation value 2.5 at offset 20",
    );

    let mut bad_action = vec![row(1, 0, 1, 0, 0.5)];
    bad_action[0][147] = 7.0;
    expect(
        write("bad_action.npy", &bad_action),
        "action 7 is not an integer in 0..7",
    );

    let mut bad_return = vec![row(1, 0, 2, 0, 0.5), row(1, 1, 2, 0, 0.5)];
    bad_return[1][148] = 0.4;
    expect(
        write("bad_return.npy", &bad_return),
        "return column says 0.5 but its rewards sum to 0.4",
    );

    let duplicate = vec![row(1, 0, 2, 0, 0.5), row(1, 0, 2, 0, 0.5)];
    expect(
        write("duplicate.npy", &duplicate),
        "episode 1: step 0 appears twice",
    );

    let mut negative = vec![row(1, 0, 1, 0, 0.5)];
    negative[0][297] = -3.0;
    expect(
        write("negative_episode.npy", &negative),
        "episode index -3 is not a non-negative integer",
    );

    let mut mixed_level = vec![row(1, 0, 2, 4, 0.5), row(1, 1, 2, 4, 0.5)];
    mixed_level[1][304] = 5.0;
    expect(
        write("mixed_level.npy", &mixed_level),
        "disagrees with the episode's level or return",
    );
}

#[test]
fn prefix_without_done_is_partial() {
    let path = temp_path("prefix.npy");
    // Steps 0 and 1 of a longer episode: contiguous, but the last kept step is not done.
    write_f64_matrix(
        &path,
        &matrix(&[row(5, 0, 9, 1, 0.3), row(5, 1, 9, 1, 0.3)]),
    )
    .unwrap();
    let buffer = read_paper_buffer(&path).unwrap();
    assert!(buffer.episodes.is_empty());
    assert!(
        buffer.partial[0].reason.contains("not marked done"),
        "{}",
        buffer.partial[0].reason
    );
}

#[test]
fn export_then_import_round_trips() {
    let dataset = temp_path("export_source.safetensors");
    let meta = DatasetMetadata {
        env_id: "MiniGrid-ObstructedMaze-1Dlhb-v0".to_owned(),
        rng_backend: "gym021".to_owned(),
        action_order: "upstream".to_owned(),
        obs_shape: vec![7, 7, 3],
        num_actions: 7,
        source: DatasetSource::Bot,
        source_detail: String::new(),
    };
    let mut writer = DatasetWriter::create(&dataset, meta).unwrap();
    let episodes = [(12u64, vec![3u8, 4, 5, 2]), (13, vec![0, 1, 6])];
    for (seed, actions) in &episodes {
        let obs: Vec<u8> = (0..actions.len() * 147)
            .map(|i| (i % 11) as u8 + *seed as u8)
            .collect();
        let mut rewards = vec![0.0f32; actions.len()];
        *rewards.last_mut().unwrap() = 0.8;
        writer
            .write_episode(EpisodeRef {
                level_seed: *seed,
                obs: &obs,
                actions,
                rewards: &rewards,
            })
            .unwrap();
    }
    writer.finish().unwrap();

    let npy = temp_path("exported.npy");
    let mut reader = DatasetReader::open(&dataset).unwrap();
    // Upstream index -> the paper's index (docs/MINIGRID.md 1.3).
    let upstream_to_paper = [0, 1, 2, 4, 5, 3, 6];
    assert_eq!(
        export_paper_buffer(&mut reader, &upstream_to_paper, &npy).unwrap(),
        7
    );
    let buffer = read_paper_buffer(&npy).unwrap();
    assert!(buffer.partial.is_empty());
    assert_eq!(buffer.episodes.len(), 2);
    // upstream pickup 3 -> paper 4, drop 4 -> 5, toggle 5 -> 3.
    assert_eq!(buffer.episodes[0].actions, vec![4, 5, 3, 2]);
    assert_eq!(buffer.episodes[1].actions, vec![0, 1, 6]);
    assert_eq!(buffer.episodes[0].level_seed, 12);
    assert_eq!(buffer.episodes[0].obs, reader.read_episode(0).unwrap().obs);
    assert!((buffer.episodes[1].stored_return - 0.8).abs() < 1e-6);
    // Return-to-go with the paper's gamma 0.99 on step 0 of a 3-step episode: 0.8 * 0.99^2.
    let raw = headstart_proto::dataset::npy::read_f64_matrix(&npy).unwrap();
    assert!((raw.row(4)[299] - 0.8 * 0.99 * 0.99).abs() < 1e-6);
}
