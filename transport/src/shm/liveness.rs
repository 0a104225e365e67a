//! Who is alive, told by `flock`: a process holds an exclusive lock on its lock file for as
//! long as it runs, and the kernel releases it the moment the process dies (kill -9 too).

use std::fs::{File, OpenOptions, TryLockError};
use std::path::PathBuf;

use crate::TransportError;

/// Directory of the lock files: `HEADSTART_SHM_DIR`, else `/dev/shm` (which containers
/// that share shared memory share anyway).
fn lock_dir() -> PathBuf {
    std::env::var_os("HEADSTART_SHM_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/dev/shm"))
}

pub fn subscriber_lock_path(channel: &str) -> PathBuf {
    lock_dir().join(format!("headstart-{channel}.subscriber.lock"))
}

pub fn publisher_lock_path(channel: &str, slot: usize) -> PathBuf {
    lock_dir().join(format!("headstart-{channel}.publisher-{slot}.lock"))
}

fn open(path: &PathBuf) -> Result<File, TransportError> {
    OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(path)
        .map_err(|source| TransportError::Io {
            path: path.display().to_string(),
            source,
        })
}

/// Takes the exclusive lock, or `None` when a live process holds it.
pub fn try_hold(path: &PathBuf) -> Result<Option<File>, TransportError> {
    let file = open(path)?;
    match file.try_lock() {
        Ok(()) => Ok(Some(file)),
        Err(TryLockError::WouldBlock) => Ok(None),
        Err(TryLockError::Error(source)) => Err(TransportError::Io {
            path: path.display().to_string(),
            source,
        }),
    }
}

/// True while some process holds the lock at `path`.
pub fn is_held(path: &PathBuf) -> bool {
    let Ok(file) = OpenOptions::new().read(true).open(path) else {
        return false;
    };
    // A shared probe fails exactly when an exclusive holder exists; it is released at once.
    match file.try_lock_shared() {
        Ok(()) => {
            let _ = file.unlock();
            false
        }
        Err(_) => true,
    }
}
