//! Sync-mode staging in the durable store: online episodes staged by several actors in any
//! arrival order commit to the same table (canonical order, one batch per version); staged
//! episodes and commits survive a restart (log replay) and a snapshot.

mod common;

use common::episode;
use headstart_buffer_server::config::{DemosConfig, ValidationConfig};
use headstart_buffer_server::store::DemoStore;
use headstart_buffer_server::validate::Validator;
use headstart_proto::v1::{Episode, EpisodeSource};

fn online(level: u64, obs: &[u8], ret: f32, version: u64, actor: u32) -> Episode {
    Episode {
        policy_version: version,
        actor_id: actor,
        source: EpisodeSource::Online as i32,
        ..episode(level, obs, ret)
    }
}

fn open(dir: &std::path::Path) -> DemoStore {
    let validator = Validator::new(ValidationConfig::default());
    DemoStore::open(dir, DemosConfig::default(), validator)
        .unwrap()
        .0
}

/// What BC sees: the stored episodes' levels in storage order and a seeded sample.
fn content(store: &DemoStore) -> (Vec<u64>, (Vec<u8>, Vec<u8>)) {
    store.with_table(|t| {
        let levels = t.episodes().map(|(_, s)| s.episode.level_seed).collect();
        (levels, t.sample(64, 11).unwrap())
    })
}

#[test]
fn staged_episodes_commit_in_canonical_order_and_survive_restarts() {
    let actor0 = vec![
        online(3, &[1, 2, 3], 0.0, 0, 0),
        online(1, &[4, 5], 1.0, 0, 0),
    ];
    let actor1 = vec![online(2, &[6], 0.5, 0, 1), online(0, &[7, 8], 0.0, 0, 1)];
    let first = tempfile::tempdir().unwrap();
    let store = open(first.path());
    store.stage(actor0.clone()).unwrap();
    store.stage(actor1.clone()).unwrap();
    assert_eq!(
        store.stats().episodes,
        0,
        "staged episodes wait for their commit"
    );
    assert_eq!(store.staged_episodes(), 4);
    store.commit_through(0).unwrap();
    assert_eq!(store.staged_episodes(), 0);
    let committed = content(&store);
    assert_eq!(committed.0, [0, 1, 2, 3]);

    // The other arrival order gives the same table.
    let second = tempfile::tempdir().unwrap();
    let other = open(second.path());
    other.stage(actor1).unwrap();
    other.stage(actor0).unwrap();
    other.commit_through(0).unwrap();
    assert_eq!(content(&other), committed);

    // A restart replays the staged records and the commit from the log.
    drop(store);
    let store = open(first.path());
    assert_eq!(content(&store), committed);

    // Acknowledged but uncommitted episodes survive a snapshot and a restart; a commit of
    // an older version leaves them staged.
    store.stage(vec![online(9, &[9, 9], 1.0, 1, 1)]).unwrap();
    store.commit_through(0).unwrap();
    assert_eq!(store.staged_episodes(), 1);
    store.snapshot().unwrap();
    drop(store);
    let store = open(first.path());
    assert_eq!(store.staged_episodes(), 1);
    assert_eq!(content(&store), committed);
    store.commit_through(1).unwrap();
    assert_eq!(store.stats().episodes, 5);
    drop(store);
    let store = open(first.path());
    assert_eq!(store.stats().episodes, 5);
    assert_eq!(store.staged_episodes(), 0);
}

/// The commit record is not fsynced (it is on the learner's critical path). A crash that
/// loses it loses nothing acknowledged: the episodes come back staged, and the next commit
/// puts them into the table exactly where the lost one would have.
#[test]
fn a_commit_lost_in_a_crash_leaves_its_episodes_staged_for_the_next() {
    let version0 = vec![
        online(3, &[1, 2, 3], 0.0, 0, 0),
        online(1, &[4, 5], 1.0, 0, 1),
    ];
    let version1 = vec![online(2, &[6], 0.5, 1, 0)];
    // Without a crash.
    let reference = tempfile::tempdir().unwrap();
    let store = open(reference.path());
    store.stage(version0.clone()).unwrap();
    store.commit_through(0).unwrap();
    store.stage(version1.clone()).unwrap();
    store.commit_through(1).unwrap();
    let want = content(&store);

    let dir = tempfile::tempdir().unwrap();
    let wal = dir
        .path()
        .join(headstart_buffer_server::persist::wal::FILE_NAME);
    let store = open(dir.path());
    store.stage(version0).unwrap();
    let before_commit = std::fs::metadata(&wal).unwrap().len();
    store.commit_through(0).unwrap();
    assert!(std::fs::metadata(&wal).unwrap().len() > before_commit);
    drop(store);
    // The crash: the commit, the last record written, never reached the disk.
    std::fs::OpenOptions::new()
        .write(true)
        .open(&wal)
        .unwrap()
        .set_len(before_commit)
        .unwrap();
    let store = open(dir.path());
    assert_eq!(store.stats().episodes, 0);
    assert_eq!(
        store.staged_episodes(),
        2,
        "the acknowledged episodes are back, staged"
    );
    store.stage(version1).unwrap();
    store.commit_through(1).unwrap();
    assert_eq!(content(&store), want);
}

/// An actor sends its last rollout's episodes again after a reconnect or a restart (it
/// cannot tell whether they reached the log): a batch of an (actor, version) staged
/// already, or of a committed version, changes nothing, before and after a restart and a
/// snapshot; the commits' return window comes back with the table.
#[test]
fn resent_episodes_change_nothing_and_the_return_window_survives_restarts() {
    let version0 = vec![
        online(3, &[1, 2, 3], 0.0, 0, 0),
        online(1, &[4, 5], 1.0, 0, 0),
    ];
    let other_actor = vec![online(2, &[6], 0.5, 0, 1)];
    let version1 = vec![online(4, &[7], 1.0, 1, 0)];
    let reference = tempfile::tempdir().unwrap();
    let store = open(reference.path());
    store.stage(version0.clone()).unwrap();
    store.stage(other_actor.clone()).unwrap();
    store.commit_through(0).unwrap();
    store.stage(version1.clone()).unwrap();
    store.commit_through(1).unwrap();
    let want = (content(&store), store.committed_window());
    assert_eq!(want.1.total, 4);

    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    store.stage(version0.clone()).unwrap();
    let resent = store.stage(version0.clone()).unwrap();
    assert_eq!(
        resent.episodes, 0,
        "a staged (actor, version) again is dropped"
    );
    assert_eq!(store.staged_episodes(), 2);
    store.stage(other_actor.clone()).unwrap();
    store.commit_through(0).unwrap();
    // After the commit, and after a restart, version 0's episodes are a resend.
    assert_eq!(store.stage(other_actor.clone()).unwrap().episodes, 0);
    drop(store);
    let store = open(dir.path());
    assert_eq!(store.stage(version0.clone()).unwrap().episodes, 0);
    assert_eq!(store.staged_episodes(), 0);
    store.stage(version1.clone()).unwrap();
    store.snapshot().unwrap();
    drop(store);
    let store = open(dir.path());
    assert_eq!(store.stage(version1).unwrap().episodes, 0);
    store.commit_through(1).unwrap();
    store.snapshot().unwrap();
    drop(store);
    let store = open(dir.path());
    assert_eq!(store.stage(other_actor).unwrap().episodes, 0);
    assert_eq!((content(&store), store.committed_window()), want);
}
