//! The Python peer that reads and writes Minari's files with the real `minari` package
//! (`bridge.py`, embedded in the binary and run with `python -c`), and the pipe between us:
//! one JSON line per record, an episode's line followed by its raw arrays.

use std::ffi::OsStr;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::thread::JoinHandle;

use anyhow::{Context, anyhow};
use headstart_envs::procgen::locate::python_interpreter;
use serde::de::DeserializeOwned;

use crate::cmd::bad_input;

const SCRIPT: &str = include_str!("bridge.py");
/// What the bridge needs installed; scripts/python/requirements-test.txt pins it.
const INSTALL_HINT: &str = "pip install 'minari[hdf5,create]==0.5.4' minigrid (scripts/setup.sh \
     installs it into .venv), or point HEADSTART_PYTHON at an interpreter that has it";

/// A running `bridge.py`.
pub struct Bridge {
    python: PathBuf,
    child: Child,
    stdout: BufReader<ChildStdout>,
    stdin: Option<ChildStdin>,
    stderr: Option<JoinHandle<String>>,
}

impl Bridge {
    /// Starts `bridge.py ARGS` with the located interpreter (`HEADSTART_PYTHON`, else the
    /// `.venv` beside the source tree); `feed` opens its stdin for records.
    pub fn spawn<I, S>(args: I, feed: bool) -> anyhow::Result<Bridge>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        let python = python_interpreter();
        let mut child = Command::new(&python)
            .arg("-c")
            .arg(SCRIPT)
            .args(args)
            .stdin(if feed { Stdio::piped() } else { Stdio::null() })
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|error| {
                anyhow!(
                    "cannot run the Python interpreter {} ({error}); Minari datasets go through \
                     Python's minari package: {INSTALL_HINT}",
                    python.display()
                )
            })?;
        let stdout = BufReader::new(child.stdout.take().expect("stdout is piped"));
        let stdin = child.stdin.take();
        // Drained on its own thread so a chatty peer never blocks on a full stderr pipe.
        let mut stderr = child.stderr.take().expect("stderr is piped");
        let stderr = std::thread::spawn(move || {
            let mut text = String::new();
            let _ = stderr.read_to_string(&mut text);
            text
        });
        Ok(Bridge {
            python,
            child,
            stdout,
            stdin,
            stderr: Some(stderr),
        })
    }

    /// The next JSON record. At the end of the stream (the peer stopped, usually with its
    /// own error) the peer's verdict is the error.
    pub fn read_record<T: DeserializeOwned>(&mut self) -> anyhow::Result<T> {
        let mut line = String::new();
        let read = self.stdout.read_line(&mut line);
        match read {
            Ok(0) | Err(_) => Err(self.failure("its output ended early")),
            Ok(_) => serde_json::from_str(&line).with_context(|| {
                format!("the Minari bridge sent a record this build cannot parse: {line:?}")
            }),
        }
    }

    /// Exactly `len` raw bytes (an episode's array).
    pub fn read_bytes(&mut self, len: usize) -> anyhow::Result<Vec<u8>> {
        let mut bytes = vec![0u8; len];
        if self.stdout.read_exact(&mut bytes).is_err() {
            return Err(self.failure("its output ended inside an episode"));
        }
        Ok(bytes)
    }

    /// Sends a JSON record, then raw arrays.
    pub fn send(&mut self, record: &serde_json::Value, arrays: &[&[u8]]) -> anyhow::Result<()> {
        let mut line = serde_json::to_vec(record).expect("a JSON value serialises");
        line.push(b'\n');
        let stdin = self.stdin.as_mut().expect("spawned with feed");
        let mut written = stdin.write_all(&line);
        for array in arrays {
            written = written.and_then(|()| stdin.write_all(array));
        }
        written.map_err(|_| self.failure("it stopped reading"))
    }

    /// Closes stdin (the peer sees the end of the stream) and waits for its exit.
    pub fn finish(mut self) -> anyhow::Result<()> {
        drop(self.stdin.take());
        let status = self.child.wait().context("waiting for the Minari bridge")?;
        if status.success() {
            return Ok(());
        }
        Err(self.verdict(status.code()))
    }

    /// Hangs up both pipes (a writing peer gets a broken pipe, a reading one a cut stream
    /// and removes what it wrote; either exits) and waits for it.
    pub fn abandon(self) {
        let Bridge {
            mut child,
            stdout,
            stdin,
            ..
        } = self;
        drop((stdin, stdout));
        let _ = child.wait();
    }

    /// The error for a stream that broke: the peer's own message when it failed.
    fn failure(&mut self, what: &str) -> anyhow::Error {
        drop(self.stdin.take());
        match self.child.wait() {
            Ok(status) if !status.success() => self.verdict(status.code()),
            _ => anyhow!(
                "the Minari bridge ({}) broke the protocol: {what}",
                self.python.display()
            ),
        }
    }

    /// Exit 2: the input cannot be mapped (bad input, its message names where); exit 3:
    /// minari is missing; anything else is a failure of the peer.
    fn verdict(&mut self, code: Option<i32>) -> anyhow::Error {
        let stderr = self
            .stderr
            .take()
            .and_then(|thread| thread.join().ok())
            .unwrap_or_default();
        let message = stderr.trim();
        match code {
            Some(2) => bad_input(message.lines().last().unwrap_or("bad input").to_owned()),
            Some(3) => anyhow!(
                "{} has no usable minari package ({message}): {INSTALL_HINT}",
                self.python.display()
            ),
            _ => anyhow!(
                "the Minari bridge ({}) failed (exit {code:?}):\n{message}",
                self.python.display()
            ),
        }
    }
}
