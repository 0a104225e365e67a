//! Deterministic test traffic: the payload of message `sequence` from publisher `name` is a
//! pure function of (seed, name, sequence), so a subscriber can check every byte it receives
//! without the payload having to carry any header (messages go down to 1 byte).

use std::hash::{DefaultHasher, Hash, Hasher};
use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Stdio};

/// How message sizes are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sizes {
    /// Every message has this many bytes.
    Fixed(usize),
    /// 1 B to 4 MiB: message 0 is 1 byte, message 1 is 4 MiB, then log-uniform sizes, with
    /// one message in 64 drawn from 64 KiB..4 MiB and the rest from 1 B..64 KiB (so 100,000
    /// messages stay a few GB).
    Mixed,
}

/// Largest `Mixed` message.
pub const MIXED_MAX: usize = 4 << 20;

impl std::str::FromStr for Sizes {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        if text == "mixed" {
            return Ok(Self::Mixed);
        }
        text.strip_prefix("fixed:")
            .and_then(|n| n.parse().ok())
            .filter(|&n| n > 0)
            .map(Self::Fixed)
            .ok_or_else(|| format!("sizes must be `mixed` or `fixed:<bytes>`, got {text:?}"))
    }
}

/// SplitMix64: a tiny, fast, seedable generator; statistical quality is irrelevant here.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

fn message_rng(seed: u64, name: &str, sequence: u64) -> SplitMix {
    let mut hasher = DefaultHasher::new();
    (seed, name, sequence).hash(&mut hasher);
    SplitMix(hasher.finish())
}

/// `lo * (hi/lo)^u` for u uniform in [0, 1).
fn log_uniform(rng: &mut SplitMix, lo: usize, hi: usize) -> usize {
    let u = (rng.next() >> 11) as f64 / (1u64 << 53) as f64;
    let value = (lo as f64) * ((hi as f64) / (lo as f64)).powf(u);
    (value as usize).clamp(lo, hi)
}

/// The payload of message `sequence` from `name`.
pub fn payload(seed: u64, name: &str, sequence: u64, sizes: Sizes) -> Vec<u8> {
    let mut rng = message_rng(seed, name, sequence);
    let len = match sizes {
        Sizes::Fixed(len) => len,
        Sizes::Mixed => match sequence {
            0 => 1,
            1 => MIXED_MAX,
            _ if rng.next().is_multiple_of(64) => log_uniform(&mut rng, 64 << 10, MIXED_MAX),
            _ => log_uniform(&mut rng, 1, 64 << 10),
        },
    };
    let mut bytes = Vec::with_capacity(len + 8);
    while bytes.len() < len {
        bytes.extend_from_slice(&rng.next().to_le_bytes());
    }
    bytes.truncate(len);
    bytes
}

/// A session id that differs between connections and processes.
pub fn random_session() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut hasher = DefaultHasher::new();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    (
        now.as_nanos(),
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed),
    )
        .hash(&mut hasher);
    hasher.finish()
}

/// A peer process (`headstart bench transport-peer ...`) whose stdout carries JSON lines.
pub struct PeerProcess {
    pub child: Child,
    lines: std::io::Lines<BufReader<ChildStdout>>,
}

impl PeerProcess {
    /// Starts `exe args...` with stdout piped and stderr inherited.
    pub fn spawn(exe: &std::path::Path, args: &[&str]) -> std::io::Result<Self> {
        let mut child = Command::new(exe)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()?;
        let lines = BufReader::new(child.stdout.take().expect("stdout is piped")).lines();
        Ok(Self { child, lines })
    }

    /// The next JSON line whose `event` is `event`, skipping other lines.
    pub fn next_event(&mut self, event: &str) -> std::io::Result<serde_json::Value> {
        for line in self.lines.by_ref() {
            let line = line?;
            let value: serde_json::Value = serde_json::from_str(&line)
                .map_err(|e| std::io::Error::other(format!("peer printed {line:?}: {e}")))?;
            if value["event"] == event {
                return Ok(value);
            }
        }
        Err(std::io::Error::other(format!(
            "peer exited before printing a {event:?} line"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payloads_are_deterministic_and_span_the_size_range() {
        assert_eq!(
            payload(7, "p0", 5, Sizes::Mixed),
            payload(7, "p0", 5, Sizes::Mixed)
        );
        assert_ne!(
            payload(7, "p0", 5, Sizes::Fixed(64)),
            payload(7, "p1", 5, Sizes::Fixed(64))
        );
        assert_eq!(payload(7, "p0", 0, Sizes::Mixed).len(), 1);
        assert_eq!(payload(7, "p0", 1, Sizes::Mixed).len(), MIXED_MAX);
        let lens: Vec<usize> = (2..2000)
            .map(|s| payload(1, "p", s, Sizes::Mixed).len())
            .collect();
        assert!(lens.iter().any(|&l| l < 16) && lens.iter().any(|&l| l > 64 << 10));
        assert_eq!("fixed:65536".parse::<Sizes>(), Ok(Sizes::Fixed(65536)));
        assert!("fixed:0".parse::<Sizes>().is_err());
    }
}
