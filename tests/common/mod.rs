//! What the multi-process tests share: a scratch folder, the `Train` process with its
//! stdout read as JSON lines, checks on the processes it spawned, and the roles as
//! processes ([`roles`]).

#![allow(dead_code)] // each test file uses its own part

use std::io::{BufRead, BufReader, Lines};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use serde_json::Value;

pub mod roles;

pub const EXE: &str = env!("CARGO_BIN_EXE_headstart");

/// An empty folder for one test, `<test file>-<test>-<pid>` under the target's temp dir.
pub fn scratch(test: &str) -> PathBuf {
    // Each test file compiles this module into its own crate, named after the file.
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!(
        "{}-{test}-{}",
        env!("CARGO_CRATE_NAME"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The repository root.
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The Python the tests use as a peer: `HEADSTART_PYTHON`, or the project's `.venv`
/// (scripts/setup.sh makes it); a missing one fails the test rather than skipping it.
pub fn python() -> PathBuf {
    let python = std::env::var_os("HEADSTART_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join(".venv/bin/python"));
    assert!(
        python.exists(),
        "no Python at {} (set HEADSTART_PYTHON or run scripts/setup.sh to create .venv)",
        python.display()
    );
    python
}

/// `headstart train` with stdout read line by line; SIGKILLed if the test fails early.
pub struct Train {
    pub child: Child,
    lines: Lines<BufReader<ChildStdout>>,
    /// Every pid a `spawned` line named, in order.
    pub pids: Vec<u32>,
}

impl Train {
    pub fn spawn(args: &[&str]) -> Train {
        Self::spawn_command("train", args)
    }

    /// `headstart <command> args...` (train, collect), read the same way.
    pub fn spawn_command(command: &str, args: &[&str]) -> Train {
        let mut child = Command::new(EXE)
            .arg(command)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let lines = BufReader::new(child.stdout.take().unwrap()).lines();
        Train {
            child,
            lines,
            pids: Vec::new(),
        }
    }

    /// The next stdout line (every one is JSON); remembers the pids of spawned roles.
    pub fn next(&mut self) -> Option<Value> {
        let line = self.lines.next()?.unwrap();
        let value: Value =
            serde_json::from_str(&line).unwrap_or_else(|e| panic!("train printed {line:?}: {e}"));
        if value["event"] == "spawned" {
            self.pids.push(value["pid"].as_u64().unwrap() as u32);
        }
        Some(value)
    }

    pub fn until(&mut self, event: &str) -> Value {
        self.until_where(event, |_| true)
    }

    /// The next `event` line that `pick` accepts.
    pub fn until_where(&mut self, event: &str, pick: impl Fn(&Value) -> bool) -> Value {
        loop {
            let value = self
                .next()
                .unwrap_or_else(|| panic!("train exited before a {event:?} line"));
            if value["event"] == event && pick(&value) {
                return value;
            }
        }
    }

    pub fn signal(&self, signal: libc::c_int) {
        // SAFETY: plain syscall on our own child.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, signal);
        }
    }
}

impl Drop for Train {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// SIGKILL to a role `train` spawned (its pid came from a `spawned` line).
pub fn kill9(pid: u32) {
    // SAFETY: plain syscall on a process the test saw spawned.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGKILL);
    }
}

/// A pid that still runs this executable (not a zombie, not a reused pid).
pub fn still_running(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    let state = stat.rsplit(')').next().unwrap_or("").trim_start();
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    !state.starts_with('Z') && String::from_utf8_lossy(&cmdline).contains("headstart")
}

pub fn read_rows(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// `headstart status --server GRPC --json`.
pub fn status(grpc: &str) -> Value {
    let out = Command::new(EXE)
        .args(["status", "--server", grpc, "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    serde_json::from_slice(&out.stdout).unwrap()
}
