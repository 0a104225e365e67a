//! The PPO loss on one minibatch (clipped surrogate, clipped value loss, entropy bonus),
//! written out step by step as CleanRL's `ppo.py` does.
//!
//! One update (`Learner::ppo_update`) runs on one of two backends (`learner.backend`,
//! [`crate::Backend`]): candle's graph (this file's loss, autograd, [`crate::grad`],
//! [`crate::adam`]) or the fused CPU path for the MiniGrid MLPs (`learner::fused`, the same
//! terms with their gradients derived by hand). Where each piece is computed:
//!
//! | piece | candle backend | fused backend |
//! |---|---|---|
//! | GAE advantages and returns | [`crate::gae::compute_gae`] (shared) | the same |
//! | advantage normalisation, per minibatch | [`normalize_advantages`] (shared) | the same |
//! | ratio `exp(logp_a - logp_old)`, clipped surrogate | [`ppo_loss`] | `fused/loss.rs` `policy_output_gradients` |
//! | entropy bonus `-ent_coef * mean(H)` | [`ppo_loss`] | `policy_output_gradients` |
//! | clipped value loss `vf_coef * 0.5 * mean(max(..))` | [`ppo_loss`] | `fused/loss.rs` `value_output_gradients` |
//! | approx KL (k3), clip fraction | [`ppo_loss`] | `policy_output_gradients` |
//! | backward through the MLPs | candle autograd | `fused/mlp.rs` `FusedMlp::backward` |
//! | grad-norm clip per network | [`crate::grad::clip_grad_norm`] | `FusedMlp::clip_grad_norm` |
//! | Adam step (eps 1e-5, no decay) | [`crate::adam::Adam::step`] | `FusedMlp::adam_step` |
//! | BC cross-entropy and its step | `crate::bc::bc_loss`, `Learner::bc_step` | `fused/loss.rs` `bc_output_gradients`, `FusedMlps::bc_step` |
//! | explained variance (logged) | [`explained_variance`] (shared) | the same |
//!
//! `learner/tests/fused.rs` holds the two backends to the same gradients and whole updates.

use candle_core::{D, Tensor};
use candle_nn::ops::log_softmax;
use headstart_policy::Network;

use crate::config::PpoConfig;
use crate::error::LearnerError;

/// One minibatch, on the network's device.
pub struct Minibatch {
    /// `[B, ...]` f32 observations.
    pub obs: Tensor,
    /// `[B]` u32 actions taken.
    pub actions: Tensor,
    /// `[B]` log pi_old(a|s).
    pub old_log_probs: Tensor,
    /// `[B]` V_old(s).
    pub old_values: Tensor,
    /// `[B]` advantages, already normalised per minibatch.
    pub advantages: Tensor,
    /// `[B]` GAE returns (value targets).
    pub returns: Tensor,
}

/// The loss to differentiate plus the scalars PPO logs.
pub struct PpoLoss {
    /// `policy_loss - ent_coef * entropy + vf_coef * value_loss`.
    pub total: Tensor,
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    /// `mean((ratio - 1) - log ratio)`, the low-variance KL estimator (Schulman's k3).
    pub approx_kl: f32,
    /// Fraction of rows whose ratio left `[1 - clip, 1 + clip]`.
    pub clipfrac: f32,
}

/// Normalises advantages to zero mean and unit std (unbiased std, +1e-8, as PyTorch's
/// `.std()` in CleanRL and the paper's code).
pub fn normalize_advantages(adv: &[f32]) -> Vec<f32> {
    let n = adv.len() as f64;
    let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / n;
    let var = if adv.len() > 1 {
        adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    let std = var.sqrt();
    adv.iter()
        .map(|&a| ((a as f64 - mean) / (std + 1e-8)) as f32)
        .collect()
}

/// The PPO loss of `net` on `mb`.
pub fn ppo_loss(net: &Network, mb: &Minibatch, cfg: &PpoConfig) -> Result<PpoLoss, LearnerError> {
    let out = net.forward(&mb.obs)?;
    // New log-probabilities of the taken actions and the policy entropy.
    let logp_all = log_softmax(&out.logits, D::Minus1)?;
    let new_log_probs = logp_all.gather(&mb.actions.unsqueeze(1)?, 1)?.squeeze(1)?;
    let entropy = (logp_all.exp()? * &logp_all)?
        .sum(D::Minus1)?
        .neg()?
        .mean_all()?;

    // Probability ratio pi_new / pi_old, through the log for stability.
    let log_ratio = (&new_log_probs - &mb.old_log_probs)?;
    let ratio = log_ratio.exp()?;

    // Diagnostics (no gradient needed): approx KL (k3 estimator) and clip fraction.
    let approx_kl = ((&ratio - 1.0)? - &log_ratio)?.mean_all()?.detach();
    let clipfrac = (&ratio - 1.0)?
        .abs()?
        .gt(cfg.clip)?
        .to_dtype(candle_core::DType::F32)?
        .mean_all()?;

    // Clipped surrogate objective: max of the two negated surrogates, averaged.
    let pg1 = (mb.advantages.neg()? * &ratio)?;
    let pg2 = (mb.advantages.neg()? * ratio.clamp(1.0 - cfg.clip, 1.0 + cfg.clip)?)?;
    let policy_loss = pg1.maximum(&pg2)?.mean_all()?;

    // Value loss with elementwise clipping (baselines/CleanRL): the clipped prediction stays
    // within +-clip of the old value; take the larger squared error per row, then 0.5 * mean.
    // (The paper's code takes the max of the two batch means instead: docs/METHOD.md 6.8.)
    let values = out.values;
    let unclipped = (&values - &mb.returns)?.sqr()?;
    let v_clipped = (&mb.old_values + (&values - &mb.old_values)?.clamp(-cfg.clip, cfg.clip)?)?;
    let clipped = (&v_clipped - &mb.returns)?.sqr()?;
    let value_loss = (unclipped.maximum(&clipped)?.mean_all()? * 0.5)?;

    // Total loss: policy - entropy bonus + weighted value loss.
    let total = ((&policy_loss - (&entropy * cfg.ent_coef)?)? + (&value_loss * cfg.vf_coef)?)?;
    Ok(PpoLoss {
        total,
        policy_loss: policy_loss.to_scalar()?,
        value_loss: value_loss.to_scalar()?,
        entropy: entropy.to_scalar()?,
        approx_kl: approx_kl.to_scalar()?,
        clipfrac: clipfrac.to_scalar()?,
    })
}

/// `1 - Var(returns - values) / Var(returns)` over the whole batch (NaN when returns are constant).
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    let var = |xs: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = xs.collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64
    };
    let var_y = var(&mut returns.iter().map(|&r| r as f64));
    let var_res = var(&mut returns
        .iter()
        .zip(values)
        .map(|(&r, &v)| r as f64 - v as f64));
    if var_y == 0.0 {
        f64::NAN
    } else {
        1.0 - var_res / var_y
    }
}
