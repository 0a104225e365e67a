//! A restart on a damaged data directory: a torn tail of the log is cut (the acknowledged
//! records before it survive), damage followed by intact records is refused with the file
//! and offset named, and a damaged snapshot is refused; generated at every offset, plus
//! random damage, none of it may panic or allocate without bound. Also mutated server
//! configs. The same files seed the fuzz targets (`fuzz/`, docs/BENCHMARKS.md).

#[path = "../../tests/support/mutate.rs"]
mod mutate;

mod common;

use std::path::Path;

use headstart_buffer_server::config::{DemosConfig, ServerConfig, ValidationConfig};
use headstart_buffer_server::demos::Origin;
use headstart_buffer_server::persist::{snapshot, wal};
use headstart_buffer_server::store::DemoStore;
use headstart_buffer_server::validate::Validator;

#[global_allocator]
static ALLOC: mutate::CappedAlloc = mutate::CappedAlloc;

fn open(dir: &Path) -> Result<(DemoStore, u64), String> {
    let validator = Validator::new(ValidationConfig::default());
    let (store, _) =
        DemoStore::open(dir, DemosConfig::default(), validator).map_err(|e| e.to_string())?;
    store.with_table(|t| t.check_invariants()).unwrap();
    let episodes = store.stats().episodes;
    Ok((store, episodes))
}

/// Why opening `dir` fails; panics naming `what` should it open.
fn refusal(dir: &Path, what: &str) -> String {
    match open(dir) {
        Ok(_) => panic!("{what}: the store opened"),
        Err(message) => message,
    }
}

/// A way to damage a decoded snapshot.
type Damage = fn(&mut snapshot::Snapshot);

/// A data directory holding three acknowledged batches of one episode each; returns the
/// log's bytes and the offset where each record ends.
fn three_batches(dir: &Path) -> (Vec<u8>, Vec<usize>) {
    let (store, _) = open(dir).unwrap();
    let mut ends = Vec::new();
    for level in 0..3u8 {
        let obs = [level + 1, level + 2, 3];
        store
            .submit(
                vec![common::episode(u64::from(level), &obs, 1.0)],
                Origin::Offline,
            )
            .unwrap();
        ends.push(std::fs::metadata(dir.join(wal::FILE_NAME)).unwrap().len() as usize);
    }
    (std::fs::read(dir.join(wal::FILE_NAME)).unwrap(), ends)
}

#[test]
fn a_torn_tail_keeps_every_record_before_it() {
    let source = tempfile::tempdir().unwrap();
    let (log, ends) = three_batches(source.path());
    for len in 0..log.len() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(wal::FILE_NAME), &log[..len]).unwrap();
        let whole = ends.iter().filter(|&&end| end <= len).count() as u64;
        let (_, episodes) = open(dir.path()).unwrap_or_else(|e| panic!("cut at {len}: {e}"));
        assert_eq!(episodes, whole, "cut at {len}");
        // The torn bytes are gone: the next open sees a clean log.
        let kept = std::fs::metadata(dir.path().join(wal::FILE_NAME))
            .unwrap()
            .len();
        assert_eq!(
            kept as usize,
            ends.iter()
                .copied()
                .filter(|&e| e <= len)
                .max()
                .unwrap_or(0)
        );
    }
}

#[test]
fn damage_before_intact_records_is_refused_with_file_and_offset() {
    let source = tempfile::tempdir().unwrap();
    let (log, ends) = three_batches(source.path());
    let last_start = ends[1];
    for at in 0..log.len() {
        let mut bytes = log.clone();
        bytes[at] ^= 0x10;
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(wal::FILE_NAME), &bytes).unwrap();
        let result = open(dir.path());
        if at < last_start {
            // A damaged first or second record: the third is intact behind it.
            let message = result
                .err()
                .unwrap_or_else(|| panic!("flip at {at} accepted"));
            let record_start = [0, ends[0]].into_iter().filter(|&s| s <= at).max().unwrap();
            assert!(message.contains("demos.wal"), "{message}");
            assert!(
                message.contains(&format!("record at byte {record_start} ")),
                "flip at {at}: {message}"
            );
        } else {
            // The last record is the tail: cut, the two before it kept.
            let (_, episodes) = result.unwrap_or_else(|e| panic!("flip at {at}: {e}"));
            assert_eq!(episodes, 2, "flip at {at}");
        }
    }
}

#[test]
fn random_log_damage_never_panics() {
    let source = tempfile::tempdir().unwrap();
    let (log, _) = three_batches(source.path());
    let dir = tempfile::tempdir().unwrap();
    for bytes in mutate::mutants(&log, 3, 1500) {
        std::fs::write(dir.path().join(wal::FILE_NAME), &bytes).unwrap();
        let _ = std::fs::remove_file(dir.path().join(snapshot::FILE_NAME));
        if let Err(message) = open(dir.path()) {
            assert!(message.contains("demos.wal"), "{message}");
        }
    }
}

/// A snapshot with the log it replaced emptied.
fn snapshot_bytes(dir: &Path) -> Vec<u8> {
    three_batches(dir);
    let (store, _) = open(dir).unwrap();
    store.snapshot().unwrap();
    std::fs::read(dir.join(snapshot::FILE_NAME)).unwrap()
}

#[test]
fn a_damaged_snapshot_is_refused_and_never_panics() {
    let source = tempfile::tempdir().unwrap();
    let valid = snapshot_bytes(source.path());
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(snapshot::FILE_NAME), &valid).unwrap();
    assert_eq!(open(dir.path()).unwrap().1, 3);
    for bytes in mutate::mutants(&valid, 4, 1500) {
        let _ = std::fs::remove_file(dir.path().join(wal::FILE_NAME));
        std::fs::write(dir.path().join(snapshot::FILE_NAME), &bytes).unwrap();
        let message = refusal(dir.path(), "a damaged snapshot is refused");
        assert!(message.contains("demos.snapshot is corrupt"), "{message}");
    }
}

/// Checksum-valid snapshots whose content no live table could have written: each is
/// refused naming the snapshot and what is wrong, never restored (duplicate ids broke the
/// row totals; a zero-dimension schema made `DemoTable::restore` divide by zero).
#[test]
fn an_inconsistent_snapshot_is_refused_with_what_is_wrong() {
    let source = tempfile::tempdir().unwrap();
    snapshot_bytes(source.path());
    let valid = snapshot::read(source.path()).unwrap().unwrap();
    let cases: [(&str, Damage); 6] = [
        ("repeats id", |s| s.episodes[1].id = s.episodes[0].id),
        ("not below next_episode_id", |s| s.next_episode_id = 0),
        ("keeps 0 rows", |s| s.episodes[0].kept_rows = 0),
        ("keeps 99 rows", |s| s.episodes[0].kept_rows = 99),
        ("no zero dimension", |s| s.obs_shape = vec![0]),
        ("repeats an earlier one", |s| {
            s.count_keys[1] = s.count_keys[0].clone()
        }),
    ];
    for (expected, damage) in cases {
        let mut snap = valid.clone();
        damage(&mut snap);
        let dir = tempfile::tempdir().unwrap();
        snapshot::write(dir.path(), &snap).unwrap();
        let message = refusal(dir.path(), expected);
        assert!(message.contains("demos.snapshot is corrupt"), "{message}");
        assert!(message.contains(expected), "{expected}: {message}");
    }
}

#[test]
fn mutated_server_configs_are_errors_not_panics() {
    let valid = toml::to_string(&ServerConfig::default()).unwrap();
    ServerConfig::parse(&valid).unwrap();
    for bytes in mutate::mutants(valid.as_bytes(), 5, 2000) {
        if let Ok(text) = std::str::from_utf8(&bytes) {
            let _ = ServerConfig::parse(text);
        }
    }
}

/// Writes the fuzz targets' seeds (`fuzz/corpus/<target>/seed-*`; the first byte picks
/// the raw-file mode).
#[test]
#[ignore = "run by hand to refresh the fuzz seeds"]
fn write_fuzz_seeds() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus");
    let source = tempfile::tempdir().unwrap();
    let (log, _) = three_batches(source.path());
    let other = tempfile::tempdir().unwrap();
    let snap = snapshot_bytes(other.path());
    let config = toml::to_string(&ServerConfig::default()).unwrap();
    for (target, bytes) in [
        ("wal", log),
        ("snapshot", snap),
        ("config", config.into_bytes()),
    ] {
        std::fs::create_dir_all(corpus.join(target)).unwrap();
        let mut seed = vec![if target == "config" { 1 } else { 0 }];
        seed.extend_from_slice(&bytes);
        std::fs::write(corpus.join(target).join("seed-valid"), seed).unwrap();
    }
}
