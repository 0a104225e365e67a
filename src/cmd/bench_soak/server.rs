//! The buffer server a soak or broadcast run loads: a `headstart buffer-server` child it
//! starts (async rollouts, a metrics endpoint, its own data dir) or one given by address;
//! its resident set read from `/proc/PID/status`, its counters from Stats and `/metrics`.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use headstart_buffer_server::client::{self, Client};
use headstart_proto::v1::{StatsReply, StatsRequest};
use headstart_transport::probe::PeerProcess;

use crate::cmd::bad_input;

/// Where the load goes.
pub struct Target {
    pub grpc: String,
    /// For the RSS series (absent: an external server given without `--server-pid`).
    pub pid: Option<u32>,
    /// `host:port` of its Prometheus endpoint (absent: no demos count at the end).
    pub metrics: Option<String>,
    /// The child and its data dir, when this run started the server.
    spawned: Option<(PeerProcess, PathBuf)>,
}

/// How a spawned server is configured.
pub struct SpawnOptions {
    pub capacity: usize,
    pub max_policy_lag: u64,
    pub verify_demos: bool,
}

impl Target {
    /// Starts `headstart buffer-server` on a free loopback port with async rollouts.
    pub fn spawn(options: &SpawnOptions) -> anyhow::Result<Self> {
        let dir = std::env::temp_dir().join(format!("headstart-bench-soak-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        // Async mode: the simulated actors never wait for a version (sync mode would make
        // the run's rate the learner's cycle, not the server's); the learner takes what is
        // there and drops what is more than `max_policy_lag` behind.
        let config = format!(
            "[demos]\ncapacity = {}\n\n[rollouts]\nmode = \"async\"\nmax_policy_lag = {}\n",
            options.capacity, options.max_policy_lag
        );
        let config_path = dir.join("server.toml");
        std::fs::write(&config_path, config)?;
        // A port that was free a moment ago: the exporter binds it itself.
        let metrics = std::net::TcpListener::bind("127.0.0.1:0")?
            .local_addr()?
            .to_string();
        let data = dir.join("data");
        let exe = std::env::current_exe().context("finding the headstart binary")?;
        let args = [
            "buffer-server",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
            data.to_str().context("temp dir is not UTF-8")?,
            "--config",
            config_path.to_str().context("temp dir is not UTF-8")?,
            "--metrics",
            &metrics,
            "--verify-demos",
            if options.verify_demos {
                "true"
            } else {
                "false"
            },
        ];
        let mut child = PeerProcess::spawn(&exe, &args).context("starting buffer-server")?;
        let ready = child
            .next_event("ready")
            .context("waiting for buffer-server to be ready")?;
        let grpc = ready["grpc"]
            .as_str()
            .context("buffer-server's ready line has no grpc address")?
            .to_owned();
        Ok(Self {
            grpc,
            pid: Some(child.child.id()),
            metrics: Some(metrics),
            spawned: Some((child, dir)),
        })
    }

    /// A server someone else runs.
    pub fn external(grpc: String, pid: Option<u32>, metrics: Option<String>) -> Self {
        Self {
            grpc,
            pid,
            metrics,
            spawned: None,
        }
    }

    pub fn spawned(&self) -> bool {
        self.spawned.is_some()
    }

    pub async fn connect(&self) -> anyhow::Result<Client> {
        client::connect(&self.grpc, &Default::default())
            .await
            .with_context(|| format!("connecting to {}", self.grpc))
    }

    pub async fn stats(&self) -> anyhow::Result<StatsReply> {
        Ok(self
            .connect()
            .await?
            .stats(StatsRequest {})
            .await
            .context("Stats")?
            .into_inner())
    }

    /// The Prometheus text of the metrics endpoint, when there is one.
    pub fn scrape(&self) -> anyhow::Result<Option<String>> {
        let Some(addr) = &self.metrics else {
            return Ok(None);
        };
        scrape(addr).map(Some)
    }

    /// Stops a spawned server (SIGTERM: its clean shutdown writes a final snapshot) and
    /// removes its data dir.
    pub fn stop(&mut self) -> anyhow::Result<()> {
        if let Some((mut child, dir)) = self.spawned.take() {
            let pid = child.child.id() as libc::pid_t;
            // SAFETY: signalling our own child by its pid.
            unsafe { libc::kill(pid, libc::SIGTERM) };
            let status = child.child.wait()?;
            let _ = std::fs::remove_dir_all(&dir);
            if !status.success() {
                anyhow::bail!("buffer-server exited with {status} on SIGTERM");
            }
        }
        Ok(())
    }
}

impl Drop for Target {
    fn drop(&mut self) {
        if let Some((child, dir)) = self.spawned.as_mut() {
            let _ = child.child.kill();
            let _ = child.child.wait();
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// `--server ADDR` with its optional pid and metrics address, checked.
pub fn external_target(
    grpc: &str,
    pid: Option<u32>,
    metrics: Option<&str>,
) -> anyhow::Result<Target> {
    if let Some(pid) = pid
        && resident_kb(pid).is_none()
    {
        return Err(bad_input(format!(
            "--server-pid {pid}: no such process (or /proc/{pid}/status has no VmRSS)"
        )));
    }
    Ok(Target::external(
        grpc.to_owned(),
        pid,
        metrics.map(str::to_owned),
    ))
}

/// Samples a process's resident set every `interval` (and once more at the stop).
pub struct RssSampler {
    pid: Option<u32>,
    start: std::time::Instant,
    series: Arc<Mutex<Vec<(f64, u64)>>>,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl RssSampler {
    /// Starts sampling (nothing when `pid` is None); call inside a tokio runtime.
    pub fn start(pid: Option<u32>, interval: Duration) -> Self {
        let start = std::time::Instant::now();
        let series = Arc::new(Mutex::new(Vec::new()));
        let task = pid.map(|pid| {
            let series = Arc::clone(&series);
            tokio::spawn(async move {
                let mut tick = tokio::time::interval(interval);
                loop {
                    tick.tick().await;
                    let Some(kb) = resident_kb(pid) else { return };
                    let t = start.elapsed().as_secs_f64();
                    series.lock().expect("rss lock").push((t, kb));
                }
            })
        });
        Self {
            pid,
            start,
            series,
            task,
        }
    }

    /// The latest sample, for the progress line.
    pub fn last_mib(&self) -> String {
        match self.series.lock().expect("rss lock").last() {
            Some(&(_, kb)) => format!("{:.0} MiB", kb as f64 / 1024.0),
            None => "-".into(),
        }
    }

    /// Stops sampling; the `(seconds since start, KiB)` series, a last sample included.
    pub async fn stop(mut self) -> Vec<(f64, u64)> {
        if let Some(task) = self.task.take() {
            task.abort();
            let _ = task.await;
        }
        let mut series = std::mem::take(&mut *self.series.lock().expect("rss lock"));
        if let Some(kb) = self.pid.and_then(resident_kb) {
            series.push((self.start.elapsed().as_secs_f64(), kb));
        }
        series
    }
}

/// VmRSS of `pid` in KiB.
pub fn resident_kb(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|line| line.strip_prefix("VmRSS:"))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|kb| kb.parse().ok())
}

/// CPU time (user + system, all threads) `pid` has used so far, in seconds.
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name (which may hold spaces): state is the
    // 3rd field, utime the 14th and stime the 15th.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (ticks > 0).then(|| (utime + stime) / ticks as f64)
}

fn scrape(addr: &str) -> anyhow::Result<String> {
    let mut http = std::net::TcpStream::connect(addr)
        .with_context(|| format!("connecting to the metrics endpoint {addr}"))?;
    http.set_read_timeout(Some(Duration::from_secs(30)))?;
    http.write_all(b"GET /metrics HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")?;
    let mut text = String::new();
    http.read_to_string(&mut text)?;
    let (head, body) = text
        .split_once("\r\n\r\n")
        .with_context(|| format!("{addr}/metrics: no HTTP response"))?;
    if !head.starts_with("HTTP/1.1 200") {
        anyhow::bail!(
            "{addr}/metrics answered {:?}",
            head.lines().next().unwrap_or("")
        );
    }
    Ok(body.to_owned())
}

/// The value of `name{labels}` (labels exactly as written, e.g. `source="demos"`; empty for
/// none) in Prometheus text; a counter never incremented is absent and reads 0.
pub fn metric(text: &str, name: &str, labels: &str) -> f64 {
    let key = if labels.is_empty() {
        name.to_owned()
    } else {
        format!("{name}{{{labels}}}")
    };
    text.lines()
        .filter(|line| !line.starts_with('#'))
        .find_map(|line| {
            let (series, value) = line.rsplit_once(' ')?;
            (series == key).then(|| value.parse().ok())?
        })
        .unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metric_reads_labelled_and_bare_series_and_absent_is_zero() {
        let text = "# TYPE headstart_demos_inserted_episodes_total counter\n\
                    headstart_demos_inserted_episodes_total{source=\"demos\"} 12\n\
                    headstart_demos_inserted_episodes_total{source=\"online\"} 340\n\
                    headstart_demo_rows 9981\n";
        let name = "headstart_demos_inserted_episodes_total";
        assert_eq!(metric(text, name, "source=\"demos\""), 12.0);
        assert_eq!(metric(text, name, "source=\"online\""), 340.0);
        assert_eq!(metric(text, "headstart_demo_rows", ""), 9981.0);
        assert_eq!(metric(text, "headstart_rollout_steps_total", ""), 0.0);
    }

    #[test]
    fn resident_set_and_cpu_time_of_this_process_are_read() {
        assert!(resident_kb(std::process::id()).unwrap() > 0);
        assert_eq!(resident_kb(u32::MAX), None);
        // Spin until the kernel has charged this process at least one clock tick. A fixed
        // wall-clock spin is not enough on a loaded machine: a niced test process can be
        // preempted for the whole spin and be charged nothing. The deadline only bounds a
        // broken reader, which would read 0 forever.
        let spin = std::time::Instant::now();
        let mut charged = 0.0;
        while charged == 0.0 && spin.elapsed() < Duration::from_secs(20) {
            std::hint::black_box(spin.elapsed());
            charged = cpu_seconds(std::process::id()).unwrap();
        }
        assert!(charged > 0.0, "no CPU time read after 20 s of spinning");
        assert_eq!(cpu_seconds(u32::MAX), None);
    }
}
