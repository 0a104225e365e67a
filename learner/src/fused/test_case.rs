//! What the fused-vs-candle tests share: a minibatch built from a network's own outputs, the
//! same minibatch as candle's [`Minibatch`] and as the fused [`PpoRows`], and the comparisons.

use candle_core::{D, Device, Tensor};
use candle_nn::ops::log_softmax;
use headstart_policy::{ModelSpec, Network, Params};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::loss::{PpoRowStats, PpoRows};
use crate::learner::seeded_rng;
use crate::ppo::{Minibatch, PpoLoss, normalize_advantages};

/// A network initialised from `init_seed` and a minibatch of `batch` rows (observation bytes
/// below `obs_below`) whose old log-probs and values are the current ones moved by up to
/// +-0.5, so rows fall on both sides of both clips.
pub(super) struct Case {
    pub(super) spec: ModelSpec,
    pub(super) params: Params,
    pub(super) net: Network,
    pub(super) obs: Vec<u8>,
    pub(super) actions: Vec<u8>,
    pub(super) old_log_probs: Vec<f32>,
    pub(super) old_values: Vec<f32>,
    pub(super) returns: Vec<f32>,
    pub(super) advantages: Vec<f32>,
    /// Row indices `0..batch`, as [`PpoRows::indices`] takes them.
    pub(super) indices: Vec<u32>,
}

impl Case {
    pub(super) fn new(
        spec: ModelSpec,
        init_seed: u64,
        batch: usize,
        data_seed: u64,
        obs_below: u16,
    ) -> Case {
        let dev = Device::Cpu;
        let params = Params::init(&spec, &mut seeded_rng(init_seed, 1), &dev).unwrap();
        let net = Network::new(&spec, &params.tensor_map(), &dev).unwrap();
        let mut rng = Pcg64::seed_from_u64(data_seed);
        let obs: Vec<u8> = (0..batch * spec.obs_len())
            .map(|_| rng.random_range(0..obs_below) as u8)
            .collect();
        let num_actions = spec.num_actions() as u8;
        let actions: Vec<u8> = (0..batch)
            .map(|_| rng.random_range(0..num_actions))
            .collect();
        let out = net.forward(&net.obs_tensor(&obs).unwrap()).unwrap();
        let logp: Vec<Vec<f32>> = log_softmax(&out.logits, D::Minus1)
            .unwrap()
            .to_vec2()
            .unwrap();
        let values: Vec<f32> = out.values.to_vec1().unwrap();
        let old_log_probs = (0..batch)
            .map(|i| logp[i][actions[i] as usize] + rng.random_range(-0.5..0.5))
            .collect();
        let old_values = values
            .iter()
            .map(|v| v + rng.random_range(-0.5..0.5))
            .collect();
        let returns = (0..batch).map(|_| rng.random_range(-1.0..1.0)).collect();
        let raw: Vec<f32> = (0..batch).map(|_| rng.random_range(-2.0..2.0)).collect();
        Case {
            spec,
            params,
            net,
            obs,
            actions,
            old_log_probs,
            old_values,
            returns,
            advantages: normalize_advantages(&raw),
            indices: (0..batch as u32).collect(),
        }
    }

    /// The demo or minibatch actions as candle's `u32` tensor.
    pub(super) fn action_tensor(&self) -> Tensor {
        let actions: Vec<u32> = self.actions.iter().map(|&a| a as u32).collect();
        Tensor::from_vec(actions, self.actions.len(), &Device::Cpu).unwrap()
    }

    /// The minibatch as the candle path takes it.
    pub(super) fn minibatch(&self) -> Minibatch {
        let (dev, batch) = (&Device::Cpu, self.actions.len());
        Minibatch {
            obs: self.net.obs_tensor(&self.obs).unwrap(),
            actions: self.action_tensor(),
            old_log_probs: Tensor::from_slice(&self.old_log_probs, batch, dev).unwrap(),
            old_values: Tensor::from_slice(&self.old_values, batch, dev).unwrap(),
            advantages: Tensor::from_slice(&self.advantages, batch, dev).unwrap(),
            returns: Tensor::from_slice(&self.returns, batch, dev).unwrap(),
        }
    }

    /// The same minibatch as the fused path takes it.
    pub(super) fn rows(&self) -> PpoRows<'_> {
        PpoRows {
            obs: &self.obs,
            indices: &self.indices,
            actions: &self.actions,
            old_log_probs: &self.old_log_probs,
            old_values: &self.old_values,
            returns: &self.returns,
            advantages: &self.advantages,
        }
    }
}

/// The fused loss terms equal candle's (1e-5 relative), and both clips were exercised.
pub(super) fn assert_terms_match(got: &PpoRowStats, want: &PpoLoss) {
    assert!(
        got.clipfrac > 0.05 && got.clipfrac < 0.95,
        "clipfrac {}",
        got.clipfrac
    );
    for (name, g, w) in [
        ("policy_loss", got.policy_loss, want.policy_loss),
        ("value_loss", got.value_loss, want.value_loss),
        ("entropy", got.entropy, want.entropy),
        ("approx_kl", got.approx_kl, want.approx_kl),
        ("clipfrac", got.clipfrac, want.clipfrac),
    ] {
        assert!(
            (g - w).abs() <= 1e-5 * w.abs().max(1.0),
            "{name}: {g} vs {w}"
        );
    }
}

/// `max |got - want| <= 1e-4 max(max |want|, floor)` over the tensor; a zero `floor` also
/// refuses an all-zero `want` (it would test nothing).
pub(super) fn assert_close(got: &[f32], want: &[f32], what: &str, floor: f32) {
    assert_eq!(got.len(), want.len(), "{what}");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())).max(floor);
    assert!(scale > 0.0, "{what}: an all-zero gradient tests nothing");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-4 * scale,
            "{what}[{i}]: fused {g}, candle {w} (scale {scale})"
        );
    }
}

pub(super) fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}
