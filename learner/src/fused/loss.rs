//! The losses' gradients at the network outputs, derived by hand, row by row.
//!
//! With `logp = log_softmax(z)`, `p = exp(logp)` and `B` rows:
//! - policy loss `mean(max(-A r, -A clip(r, 1-c, 1+c)))`, `r = exp(logp_a - logp_old)`:
//!   where the unclipped term is the max (it always is while `r` is inside the clip range,
//!   the two terms then being equal) `d/dz_j = -A r (1[j=a] - p_j) / B`, else 0;
//! - entropy `h = -sum_j p_j logp_j` enters as `-ent_coef mean(h)`:
//!   `d/dz_j = ent_coef p_j (logp_j + h) / B`;
//! - value loss `0.5 mean(max((v-R)^2, (v_old + clip(v - v_old, -c, c) - R)^2))`, weighted by
//!   `vf_coef`: where the unclipped error is the max `d/dv = vf_coef (v - R) / B`, else 0
//!   (the clipped branch only wins where the clip is active, and then has no gradient);
//! - behaviour cloning `mean(-logp_a)`: `d/dz_j = (p_j - 1[j=a]) / B`.

use crate::config::PpoConfig;

/// The rows of one PPO minibatch, as indices into the rollout's arrays.
pub(crate) struct PpoRows<'a> {
    /// The rollout's slot-major u8 observations.
    pub(crate) obs: &'a [u8],
    /// Rollout rows of this minibatch.
    pub(crate) indices: &'a [u32],
    pub(crate) actions: &'a [u8],
    pub(crate) old_log_probs: &'a [f32],
    pub(crate) old_values: &'a [f32],
    pub(crate) returns: &'a [f32],
    /// Normalised advantages, one per minibatch row (in `indices` order).
    pub(crate) advantages: &'a [f32],
}

/// The minibatch's loss terms (means over rows), as [`crate::ppo::PpoLoss`] reports them.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct PpoRowStats {
    pub(crate) policy_loss: f32,
    pub(crate) value_loss: f32,
    pub(crate) entropy: f32,
    pub(crate) approx_kl: f32,
    pub(crate) clipfrac: f32,
}

/// `logp` = log_softmax of one row of logits, as candle computes it (max-shifted).
fn log_softmax_row(z: &[f32], logp: &mut [f32]) {
    let max = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let sum: f32 = z.iter().map(|&v| (v - max).exp()).sum();
    let log_sum = sum.ln();
    for (l, &v) in logp.iter_mut().zip(z) {
        *l = v - max - log_sum;
    }
}

/// Fills `d_logits [B, A]` with the gradient of `policy_loss - ent_coef entropy` (the only
/// terms that reach the actor); returns those terms, KL and clip fraction (`value_loss` is
/// the critic's half, [`value_output_gradients`], and 0 here).
pub(crate) fn policy_output_gradients(
    rows: &PpoRows,
    cfg: &PpoConfig,
    logits: &[f32],
    d_logits: &mut Vec<f32>,
) -> PpoRowStats {
    let batch = rows.indices.len();
    let num_actions = logits.len() / batch;
    let inv_batch = 1.0 / batch as f32;
    let (clip, ent_coef) = (cfg.clip as f32, cfg.ent_coef as f32);
    d_logits.resize(logits.len(), 0.0);
    let mut logp = vec![0f32; num_actions];
    let (mut policy, mut entropy, mut kl, mut clipped) = (0f64, 0f64, 0f64, 0f64);
    for (row, &index) in rows.indices.iter().enumerate() {
        let i = index as usize;
        let z = &logits[row * num_actions..(row + 1) * num_actions];
        let dz = &mut d_logits[row * num_actions..(row + 1) * num_actions];
        log_softmax_row(z, &mut logp);
        let h: f32 = -logp.iter().map(|&l| l.exp() * l).sum::<f32>();
        entropy += h as f64;

        // Probability ratio through the log, clipped surrogate.
        let action = rows.actions[i] as usize;
        let advantage = rows.advantages[row];
        let log_ratio = logp[action] - rows.old_log_probs[i];
        let ratio = log_ratio.exp();
        let unclipped = -advantage * ratio;
        let clipped_term = -advantage * ratio.clamp(1.0 - clip, 1.0 + clip);
        policy += unclipped.max(clipped_term) as f64;
        kl += ((ratio - 1.0) - log_ratio) as f64;
        clipped += f64::from(u8::from((ratio - 1.0).abs() > clip));
        let d_logp = if unclipped >= clipped_term {
            -advantage * ratio * inv_batch
        } else {
            0.0
        };
        for (j, (d, &l)) in dz.iter_mut().zip(&logp).enumerate() {
            let p = l.exp();
            let onehot = if j == action { 1.0 } else { 0.0 };
            *d = d_logp * (onehot - p) + ent_coef * inv_batch * p * (l + h);
        }
    }
    let n = batch as f64;
    PpoRowStats {
        policy_loss: (policy / n) as f32,
        value_loss: 0.0,
        entropy: (entropy / n) as f32,
        approx_kl: (kl / n) as f32,
        clipfrac: (clipped / n) as f32,
    }
}

/// Fills `d_values [B]` with the gradient of `vf_coef value_loss` (the only term that
/// reaches the critic); returns the value loss.
pub(crate) fn value_output_gradients(
    rows: &PpoRows,
    cfg: &PpoConfig,
    values: &[f32],
    d_values: &mut Vec<f32>,
) -> f32 {
    let batch = rows.indices.len();
    let inv_batch = 1.0 / batch as f32;
    let (clip, vf_coef) = (cfg.clip as f32, cfg.vf_coef as f32);
    d_values.resize(batch, 0.0);
    let mut value = 0f64;
    for (row, &index) in rows.indices.iter().enumerate() {
        let i = index as usize;
        // Elementwise-clipped squared error.
        let (v, ret, old) = (values[row], rows.returns[i], rows.old_values[i]);
        let err_unclipped = (v - ret) * (v - ret);
        let v_clipped = old + (v - old).clamp(-clip, clip);
        let err_clipped = (v_clipped - ret) * (v_clipped - ret);
        value += err_unclipped.max(err_clipped) as f64;
        d_values[row] = if err_unclipped >= err_clipped {
            vf_coef * (v - ret) * inv_batch
        } else {
            0.0
        };
    }
    (0.5 * value / batch as f64) as f32
}

/// Fills `d_logits [B, A]` with the gradient of `mean(-logp_a)`; returns that loss.
pub(crate) fn bc_output_gradients(actions: &[u8], logits: &[f32], d_logits: &mut Vec<f32>) -> f32 {
    let batch = actions.len();
    let num_actions = logits.len() / batch;
    let inv_batch = 1.0 / batch as f32;
    d_logits.resize(logits.len(), 0.0);
    let mut logp = vec![0f32; num_actions];
    let mut loss = 0f64;
    for (row, &action) in actions.iter().enumerate() {
        let z = &logits[row * num_actions..(row + 1) * num_actions];
        log_softmax_row(z, &mut logp);
        loss -= logp[action as usize] as f64;
        let dz = &mut d_logits[row * num_actions..(row + 1) * num_actions];
        for (j, (d, &l)) in dz.iter_mut().zip(&logp).enumerate() {
            let onehot = if j == action as usize { 1.0 } else { 0.0 };
            *d = (l.exp() - onehot) * inv_batch;
        }
    }
    (loss / batch as f64) as f32
}
