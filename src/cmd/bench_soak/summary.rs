//! What a soak run's raw samples say: latency percentiles and the RSS verdict.

use serde_json::{Value, json};

use crate::cmd::bench_buffer::percentile;

/// `{calls, p50, p99, max}` in milliseconds of call durations in seconds (nulls when none).
pub fn latency(mut seconds: Vec<f64>) -> Value {
    if seconds.is_empty() {
        return json!({"calls": 0, "p50": null, "p99": null, "max": null});
    }
    seconds.sort_by(f64::total_cmp);
    let at = |q: f64| percentile(&seconds, q) * 1e3;
    json!({
        "calls": seconds.len(),
        "p50": at(0.5),
        "p99": at(0.99),
        "max": at(1.0),
    })
}

/// How the resident set is judged: the level it settles at by the end of the run (the
/// median of the last fifth of the post-warm-up samples) may lie at most `tolerance` of its
/// level just after the warm-up (the median of the first fifth), and at least `floor_kb`
/// (the allocator's granularity for a small process), above it. Medians, not the peak:
/// the allocator holds freed buffers for a while and hands them back later, so a transient
/// peak is not growth; a leak raises the level the run ends at.
#[derive(Debug, Clone, Copy)]
pub struct RssRule {
    pub warmup_s: f64,
    pub tolerance: f64,
    pub floor_kb: u64,
}

/// The verdict on an `(elapsed s, KiB)` series: "bounded", "growing", or "unknown" (no
/// sample after the warm-up), with the levels it rests on, the peak, and the least-squares
/// slope of the post-warm-up samples.
pub fn rss_verdict(series: &[(f64, u64)], rule: RssRule) -> Value {
    let after: Vec<(f64, u64)> = series
        .iter()
        .copied()
        .filter(|&(t, _)| t >= rule.warmup_s)
        .collect();
    if after.is_empty() {
        return json!({"verdict": "unknown", "warmup_s": rule.warmup_s});
    }
    let fifth = after.len().div_ceil(5);
    let at_warmup = median_kb(&after[..fifth]);
    let at_end = median_kb(&after[after.len() - fifth..]);
    let max_after = after.iter().map(|&(_, kb)| kb).max().unwrap_or(at_warmup);
    let allowed = ((at_warmup as f64 * rule.tolerance) as u64).max(rule.floor_kb);
    let growth = at_end.saturating_sub(at_warmup);
    json!({
        "verdict": if growth <= allowed { "bounded" } else { "growing" },
        "warmup_s": rule.warmup_s,
        "tolerance": rule.tolerance,
        "floor_kb": rule.floor_kb,
        "at_warmup_kb": at_warmup,
        "at_end_kb": at_end,
        "max_after_warmup_kb": max_after,
        "growth_kb": growth,
        "allowed_kb": allowed,
        "slope_kb_per_min": slope(&after) * 60.0,
    })
}

/// The median resident size of some samples (the upper one of an even count).
fn median_kb(samples: &[(f64, u64)]) -> u64 {
    let mut kb: Vec<u64> = samples.iter().map(|&(_, kb)| kb).collect();
    kb.sort_unstable();
    kb[kb.len() / 2]
}

/// Least-squares slope (KiB per second); 0 for fewer than two samples.
fn slope(points: &[(f64, u64)]) -> f64 {
    let n = points.len() as f64;
    if points.len() < 2 {
        return 0.0;
    }
    let mean_t = points.iter().map(|p| p.0).sum::<f64>() / n;
    let mean_kb = points.iter().map(|p| p.1 as f64).sum::<f64>() / n;
    let (mut cov, mut var) = (0.0, 0.0);
    for &(t, kb) in points {
        cov += (t - mean_t) * (kb as f64 - mean_kb);
        var += (t - mean_t) * (t - mean_t);
    }
    if var == 0.0 { 0.0 } else { cov / var }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RULE: RssRule = RssRule {
        warmup_s: 10.0,
        tolerance: 0.1,
        floor_kb: 1024,
    };

    #[test]
    fn a_flat_series_after_warmup_is_bounded_and_a_rising_one_is_not() {
        let flat: Vec<(f64, u64)> = (0..30)
            .map(|t| (t as f64, if t < 10 { 1000 * t } else { 50_000 + t % 3 }))
            .collect();
        let v = rss_verdict(&flat, RULE);
        assert_eq!(v["verdict"], "bounded");
        assert_eq!(v["at_warmup_kb"], 50_001);
        let rising: Vec<(f64, u64)> = (0..30).map(|t| (t as f64, 50_000 + 1000 * t)).collect();
        let v = rss_verdict(&rising, RULE);
        assert_eq!(v["verdict"], "growing");
        assert!((v["slope_kb_per_min"].as_f64().unwrap() - 60_000.0).abs() < 1e-6);
        assert_eq!(rss_verdict(&rising[..5], RULE)["verdict"], "unknown");
    }

    #[test]
    fn a_transient_peak_that_is_handed_back_is_not_growth() {
        // Freed snapshot buffers held by the allocator for a while, then returned.
        let peak: Vec<(f64, u64)> = (0..60)
            .map(|t| {
                (
                    t as f64,
                    if (30..40).contains(&t) {
                        90_000
                    } else {
                        50_000
                    },
                )
            })
            .collect();
        let v = rss_verdict(&peak, RULE);
        assert_eq!(v["verdict"], "bounded");
        assert_eq!(v["max_after_warmup_kb"], 90_000);
        // A level that steps up and stays up is growth, even with a flat tail.
        let step: Vec<(f64, u64)> = (0..60)
            .map(|t| (t as f64, if t < 30 { 50_000 } else { 90_000 }))
            .collect();
        assert_eq!(rss_verdict(&step, RULE)["verdict"], "growing");
    }

    #[test]
    fn latency_percentiles_in_milliseconds() {
        let v = latency((1..=100).map(|ms| ms as f64 / 1e3).collect());
        assert_eq!(v["calls"], 100);
        let ms = |key: &str| v[key].as_f64().unwrap();
        assert!((ms("p50") - 51.0).abs() < 1e-9);
        assert!((ms("p99") - 99.0).abs() < 1e-9);
        assert!((ms("max") - 100.0).abs() < 1e-9);
        assert_eq!(latency(Vec::new())["p50"], Value::Null);
    }
}
