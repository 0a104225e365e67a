//! Shared by the WAL and snapshot targets: a data directory on tmpfs, and the buffer
//! server's own restart (`DemoStore::open`) on it.

use std::path::Path;
use std::sync::OnceLock;

use headstart_buffer_server::config::{DemosConfig, ValidationConfig};
use headstart_buffer_server::store::DemoStore;
use headstart_buffer_server::validate::Validator;

/// An empty data directory (tmpfs when there is one: the targets write files per input).
pub fn empty_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        tempfile::Builder::new()
            .prefix("headstart-fuzz")
            .tempdir_in("/dev/shm")
            .or_else(|_| tempfile::tempdir())
            .expect("a temp dir")
    });
    for entry in std::fs::read_dir(dir.path()).expect("read the temp dir") {
        std::fs::remove_file(entry.expect("an entry").path()).expect("remove a file");
    }
    dir.path()
}

/// Restarts the store on `dir`; an accepted directory must give a consistent table.
pub fn open(dir: &Path) {
    let validator = Validator::new(ValidationConfig::default());
    if let Ok((store, _)) = DemoStore::open(dir, DemosConfig::default(), validator) {
        store
            .with_table(|table| table.check_invariants())
            .expect("a recovered table keeps its invariants");
        let _ = store.stats();
    }
}
