//! Sampling actions from the categorical policy on the host with a seeded RNG (candle's
//! `gumbel_softmax` uses its unseedable RNG).

use rand::Rng;
use rand_pcg::Pcg64;

use crate::error::PolicyError;

/// Actions drawn for a batch and their log-probabilities under the policy.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionSample {
    pub actions: Vec<u8>,
    pub log_probs: Vec<f32>,
}

/// Rows of a `[B, num_actions]` logits buffer; a shape no action byte can index is an error.
fn logit_rows(logits: &[f32], num_actions: usize) -> Result<usize, PolicyError> {
    if num_actions == 0 || num_actions > 256 || !logits.len().is_multiple_of(num_actions) {
        return Err(PolicyError::LogitsShape {
            len: logits.len(),
            num_actions,
        });
    }
    Ok(logits.len() / num_actions)
}

/// Draws one action per row of `logits` (`[B, num_actions]`, row-major) by inverse CDF on
/// the softmax, one uniform draw per row. The log-probability is the log-softmax of the
/// chosen action, computed in f64 with the max subtracted.
pub fn sample_actions(
    logits: &[f32],
    num_actions: usize,
    rng: &mut Pcg64,
) -> Result<ActionSample, PolicyError> {
    let rows = logit_rows(logits, num_actions)?;
    let mut actions = Vec::with_capacity(rows);
    let mut log_probs = Vec::with_capacity(rows);
    let mut probs = vec![0f64; num_actions];
    for row in logits.chunks_exact(num_actions) {
        let max = row.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x)) as f64;
        let mut total = 0.0;
        for (p, &x) in probs.iter_mut().zip(row) {
            *p = (x as f64 - max).exp();
            total += *p;
        }
        let u: f64 = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let mut chosen = num_actions - 1;
        for (a, &p) in probs.iter().enumerate() {
            acc += p;
            if u < acc {
                chosen = a;
                break;
            }
        }
        actions.push(chosen as u8);
        log_probs.push(((row[chosen] as f64 - max) - total.ln()) as f32);
    }
    Ok(ActionSample { actions, log_probs })
}

/// The most likely action of every row of `logits` (`[B, num_actions]`, row-major; ties go
/// to the lowest index) and its log-probability, as [`sample_actions`] computes it: the
/// greedy policy, which evaluations can ask for instead of sampling.
pub fn greedy_actions(logits: &[f32], num_actions: usize) -> Result<ActionSample, PolicyError> {
    let rows = logit_rows(logits, num_actions)?;
    let mut actions = Vec::with_capacity(rows);
    let mut log_probs = Vec::with_capacity(rows);
    for row in logits.chunks_exact(num_actions) {
        let mut chosen = 0;
        for (a, &x) in row.iter().enumerate() {
            if x > row[chosen] {
                chosen = a;
            }
        }
        let max = row[chosen] as f64;
        let total: f64 = row.iter().map(|&x| (x as f64 - max).exp()).sum();
        actions.push(chosen as u8);
        log_probs.push((-total.ln()) as f32);
    }
    Ok(ActionSample { actions, log_probs })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn frequencies_follow_the_softmax_and_log_probs_are_exact() {
        let logits = [0.0f32, (2f32).ln(), (3f32).ln()]; // probs 1/6, 2/6, 3/6
        let mut rng = Pcg64::seed_from_u64(7);
        let rows = 60_000;
        let batch: Vec<f32> = logits.iter().copied().cycle().take(rows * 3).collect();
        let s = sample_actions(&batch, 3, &mut rng).unwrap();
        let mut counts = [0usize; 3];
        for (&a, &lp) in s.actions.iter().zip(&s.log_probs) {
            counts[a as usize] += 1;
            let want = ((a as f64 + 1.0) / 6.0).ln();
            assert!((lp as f64 - want).abs() < 1e-6);
        }
        for (a, &c) in counts.iter().enumerate() {
            let p = c as f64 / rows as f64;
            let want = (a as f64 + 1.0) / 6.0;
            assert!((p - want).abs() < 0.01, "action {a}: {p} vs {want}");
        }
    }

    #[test]
    fn greedy_takes_the_first_largest_logit() {
        let s = greedy_actions(&[0.0, 2.0, 1.0, 3.0, 3.0, -1.0], 3).unwrap();
        assert_eq!(s.actions, [1, 0]);
        let want = -(1.0f64 + (-1.0f64).exp() + (-2.0f64).exp()).ln();
        assert!((s.log_probs[0] as f64 - want).abs() < 1e-6);
        assert!(greedy_actions(&[0.0; 5], 7).is_err());
    }

    #[test]
    fn bad_shape_is_an_error() {
        let mut rng = Pcg64::seed_from_u64(0);
        assert!(matches!(
            sample_actions(&[0.0; 5], 7, &mut rng),
            Err(PolicyError::LogitsShape { .. })
        ));
    }
}
