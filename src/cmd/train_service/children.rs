//! The run's child processes: this executable again, one role each. Every child gets its
//! own process group (a terminal's Ctrl-C reaches only the service, which then stops the
//! roles in order), `SIGTERM` should the service die (`PR_SET_PDEATHSIG`), stderr into
//! `logs/<role>.log`, and its stdout lines forwarded, as [`Event`]s, to one channel.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::Duration;

use anyhow::Context;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::sync::mpsc;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    Server,
    Submit,
    Learner,
    Actor(usize),
    Evaluator,
}

impl Role {
    pub fn name(self) -> String {
        match self {
            Role::Server => "buffer-server".into(),
            Role::Submit => "demos-submit".into(),
            Role::Learner => "learner".into(),
            Role::Actor(i) => format!("actor-{i}"),
            Role::Evaluator => "evaluator".into(),
        }
    }
}

#[derive(Debug)]
pub enum Event {
    Line(Role, String),
    Exited(Role, std::io::Result<ExitStatus>),
}

pub struct Children {
    exe: PathBuf,
    logs: PathBuf,
    sender: mpsc::UnboundedSender<Event>,
    events: mpsc::UnboundedReceiver<Event>,
    /// Running children by role: their pids.
    running: BTreeMap<Role, u32>,
}

impl Children {
    pub fn new(exe: PathBuf, logs: PathBuf) -> anyhow::Result<Self> {
        std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
        let (sender, events) = mpsc::unbounded_channel();
        Ok(Self {
            exe,
            logs,
            sender,
            events,
            running: BTreeMap::new(),
        })
    }

    pub fn log_path(&self, role: Role) -> PathBuf {
        self.logs.join(format!("{}.log", role.name()))
    }

    /// Starts `role`; returns its pid.
    pub fn spawn(&mut self, role: Role, args: &[String]) -> anyhow::Result<u32> {
        let log = open_log(&self.log_path(role))?;
        let mut command = tokio::process::Command::new(&self.exe);
        command
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log)
            .process_group(0)
            .kill_on_drop(true);
        for variable in super::tls::VARIABLES {
            command.env_remove(variable);
        }
        // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
        unsafe {
            command.pre_exec(|| {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let mut child = command
            .spawn()
            .with_context(|| format!("starting {}", role.name()))?;
        let pid = child.id().context("child pid")?;
        let stdout = child.stdout.take().context("child stdout")?;
        let sender = self.sender.clone();
        tokio::spawn(async move {
            let mut lines = BufReader::new(stdout).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                if sender.send(Event::Line(role, line)).is_err() {
                    break;
                }
            }
            let status = child.wait().await;
            let _ = sender.send(Event::Exited(role, status));
        });
        self.running.insert(role, pid);
        Ok(pid)
    }

    /// The pid of `role`, while it runs.
    pub fn pid(&self, role: Role) -> Option<u32> {
        self.running.get(&role).copied()
    }

    /// The next event; an `Exited` role is forgotten.
    pub async fn next(&mut self) -> Event {
        let event = self.events.recv().await.expect("the sender lives in self");
        if let Event::Exited(role, _) = &event {
            self.running.remove(role);
        }
        event
    }

    /// The roles running now.
    pub fn roles(&self) -> Vec<Role> {
        self.running.keys().copied().collect()
    }

    /// SIGKILL to `role` (a chaos run); its pid, if it runs.
    pub fn kill(&self, role: Role) -> Option<u32> {
        let pid = self.pid(role)?;
        self.signal(role, libc::SIGKILL);
        Some(pid)
    }

    fn signal(&self, role: Role, signal: libc::c_int) {
        if let Some(&pid) = self.running.get(&role) {
            // SAFETY: plain syscall; `pid` is our child, not yet reaped (it is in `running`).
            unsafe {
                libc::kill(pid as libc::pid_t, signal);
            }
        }
    }

    /// SIGTERM to `roles`, then up to `grace` for them to exit, then SIGKILL. Lines
    /// arriving meanwhile are dropped; returns the exit statuses.
    pub async fn stop(
        &mut self,
        roles: &[Role],
        grace: Duration,
    ) -> Vec<(Role, std::io::Result<ExitStatus>)> {
        let mut pending: Vec<Role> = roles
            .iter()
            .copied()
            .filter(|r| self.running.contains_key(r))
            .collect();
        for &role in &pending {
            self.signal(role, libc::SIGTERM);
        }
        let mut exits = Vec::new();
        let deadline = tokio::time::Instant::now() + grace;
        let mut killed = false;
        while !pending.is_empty() {
            let event = if killed {
                Some(self.next().await)
            } else {
                tokio::time::timeout_at(deadline, self.next()).await.ok()
            };
            match event {
                Some(Event::Exited(role, status)) => {
                    pending.retain(|r| *r != role);
                    exits.push((role, status));
                }
                Some(Event::Line(..)) => {}
                None => {
                    for &role in &pending {
                        tracing::warn!(role = role.name(), "no exit after SIGTERM: SIGKILL");
                        self.signal(role, libc::SIGKILL);
                    }
                    killed = true;
                }
            }
        }
        exits
    }

    /// Stops everything: actors and learner first, the buffer server last (it writes its
    /// final snapshot on SIGTERM).
    pub async fn stop_all(&mut self, grace: Duration) {
        let first: Vec<Role> = self
            .running
            .keys()
            .copied()
            .filter(|r| *r != Role::Server)
            .collect();
        self.stop(&first, grace).await;
        self.stop(&[Role::Server], grace).await;
    }
}

fn open_log(path: &Path) -> anyhow::Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))
}
