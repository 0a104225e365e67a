//! What a sweep does and says as a run exits: its marker and archive, the one retry, the
//! progress line with the ETA; the JSON lines on stdout and durations as a person writes them.

use std::io::Write;

use anyhow::Context;
use serde_json::{Value, json};

use super::archive::archive;
use super::marker::write_marker;
use super::runner::{Running, Sweep};

impl Sweep {
    /// Records a run that exited: marker, one line of progress, a retry if it failed first.
    pub(super) fn finish(
        &mut self,
        running: Running,
        status: std::process::ExitStatus,
        live_frames: u64,
    ) -> anyhow::Result<()> {
        let Running {
            run,
            started,
            attempt,
            ..
        } = running;
        let wall_s = started.elapsed().as_secs_f64();
        let summary = std::fs::read_to_string(run.dir.join("summary.json"))
            .ok()
            .and_then(|text| serde_json::from_str::<Value>(&text).ok());
        let finished = status.success()
            && summary.as_ref().is_some_and(|s| {
                matches!(
                    s["reason"].as_str(),
                    Some("total_frames" | "target_return" | "target_test_return")
                )
            });
        if !finished {
            let why = format!(
                "{status}, reason {}; see {}",
                summary
                    .as_ref()
                    .and_then(|s| s["reason"].as_str())
                    .unwrap_or("none"),
                run.dir.join("train.log").display()
            );
            if attempt == 1 {
                self.say(format!(
                    "[sweep] {} failed ({why}): retrying once",
                    run.label()
                ));
                self.queue.push_front((run, 2));
                return Ok(());
            }
            write_marker(&run, "failed", wall_s, None)?;
            print_json(
                &json!({"event": "run_failed", "run": run.label(), "dir": run.dir, "why": why}),
            );
            self.finished_runs += 1;
            self.failed.push(run.label());
            self.say(format!(
                "[sweep {}/{}] {} failed twice ({why})",
                self.finished_runs,
                self.total_runs,
                run.label()
            ));
            return Ok(());
        }
        let summary = summary.unwrap_or_default();
        write_marker(&run, "done", wall_s, Some(&summary))?;
        if let Some(archived) = &run.archived {
            archive(&run.dir, archived).with_context(|| {
                format!("archiving {} into {}", run.label(), archived.display())
            })?;
        }
        let frames = summary["frames"].as_u64().unwrap_or(run.frames);
        self.finished_runs += 1;
        self.finished_frames += run.frames;
        print_json(
            &json!({"event": "run_done", "run": run.label(), "dir": run.dir, "wall_s": wall_s, "summary": summary}),
        );
        let window = match summary["return_mean100"].as_f64() {
            Some(ret) => format!("return {ret:.3} (full window)"),
            None => "no full window".to_owned(),
        };
        self.say(format!(
            "[sweep {}/{}] {}: {:.2}M frames in {:.0} s, {window}; ETA {}",
            self.finished_runs,
            self.total_runs,
            run.label(),
            frames as f64 / 1e6,
            wall_s,
            duration_text(self.eta_s(live_frames)),
        ));
        Ok(())
    }

    /// Remaining wall time: the frames left over this sweep's own rate (finished runs and
    /// the frames of the runs in progress) once it has one, the prior estimate before.
    fn eta_s(&self, live_frames: u64) -> f64 {
        let done = self.finished_frames + live_frames;
        let left = self.total_frames.saturating_sub(done) as f64;
        let elapsed = self.started.elapsed().as_secs_f64();
        if done > 0 && elapsed > 0.0 {
            left * elapsed / done as f64
        } else {
            left / (self.fps_per_job * self.jobs as f64)
        }
    }

    pub(super) fn say(&self, line: String) {
        crate::cmd::progress::say(line);
    }
}

pub(super) fn print_json(value: &Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{value}");
    let _ = out.flush();
}

/// `1h 05m`, `12m 30s`, `45s`.
pub(super) fn duration_text(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    match (s / 3600, (s % 3600) / 60, s % 60) {
        (0, 0, s) => format!("{s}s"),
        (0, m, s) => format!("{m}m {s:02}s"),
        (h, m, _) => format!("{h}h {m:02}m"),
    }
}
