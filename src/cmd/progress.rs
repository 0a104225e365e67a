//! Progress of long commands (`train`, `collect`, `sweep`, `demos generate`, `demos
//! verify`, `demos import-minari`, `demos export --format minari`, `bench learner`, `bench train`, `bench buffer`): on a terminal, one bar on stderr with position, rate and ETA, the command's
//! progress lines printed above it; elsewhere (CI, `docker logs`, a pipe) no bar, the same
//! lines one by one. The JSON lines on stdout are the same either way.
//!
//! One bar at a time, process-wide: the commands print their lines through [`say`] from
//! wherever they are, and the bar (if any) keeps itself below them.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

static BAR: Mutex<Option<ProgressBar>> = Mutex::new(None);

/// The bar of one command, moved with [`set`]; dropping it clears the bar.
pub struct Progress {
    bar: Option<ProgressBar>,
}

/// Starts the bar `[label] ▕████    ▏ pos/total unit | rate | ETA` (nothing when stderr is
/// not a terminal).
pub fn start(label: &str, total: u64, unit: &str) -> Progress {
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = ProgressBar::new(total);
        let template = format!(
            "[{label}] {{bar:40}} {{percent:>3}}% {{human_pos}}/{{human_len}} {unit} | {{msg}} | {{rate}} | ETA {{eta}}"
        );
        let style = ProgressStyle::with_template(&template)
            .expect("a valid template")
            .with_key(
                "rate",
                |state: &indicatif::ProgressState, out: &mut dyn std::fmt::Write| {
                    let _ = write!(out, "{:.0}/s", state.per_sec());
                },
            );
        bar.set_style(style);
        bar
    });
    *BAR.lock().expect("progress lock") = bar.clone();
    Progress { bar }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        *BAR.lock().expect("progress lock") = None;
    }
}

/// Moves the bar (if one is shown) to `position`, with `message` beside it.
pub fn set(position: u64, message: impl Into<String>) {
    if let Some(bar) = BAR.lock().expect("progress lock").as_ref() {
        bar.set_position(position.min(bar.length().unwrap_or(u64::MAX)));
        bar.set_message(message.into());
    }
}

/// Moves the bar (if one is shown) one step on, with `message` beside it.
pub fn advance(message: impl Into<String>) {
    if let Some(bar) = BAR.lock().expect("progress lock").as_ref() {
        bar.inc(1);
        bar.set_message(message.into());
    }
}

/// Whether a bar is shown (then per-step lines that the bar's message carries are left out).
pub fn shown() -> bool {
    BAR.lock().expect("progress lock").is_some()
}

/// A progress line on stderr: above the bar when one is shown.
pub fn say(line: impl AsRef<str>) {
    match BAR.lock().expect("progress lock").as_ref() {
        Some(bar) => bar.println(line.as_ref()),
        None => eprintln!("{}", line.as_ref()),
    }
}
