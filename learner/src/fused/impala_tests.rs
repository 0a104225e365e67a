//! The fused IMPALA steps against candle's graph: the same loss terms and gradients.

use candle_core::{D, Device, Tensor};
use candle_nn::ops::log_softmax;
use headstart_policy::{ModelSpec, Network, ParamGroup, Params};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::impala::FusedImpala;
use super::*;
use crate::bc::bc_loss;
use crate::learner::seeded_rng;
use crate::ppo::{Minibatch, normalize_advantages, ppo_loss};

/// A small IMPALA network (odd and even sides, two stages) and a 20-row minibatch whose old
/// log-probs and values are the current ones moved by up to +-0.5 (rows on both sides of
/// both clips).
struct Case {
    spec: ModelSpec,
    params: Params,
    net: Network,
    adam: Adam,
    obs: Vec<u8>,
    actions: Vec<u8>,
    old_log_probs: Vec<f32>,
    old_values: Vec<f32>,
    returns: Vec<f32>,
    advantages: Vec<f32>,
}

fn case() -> Case {
    let spec = ModelSpec::Impala {
        height: 11,
        width: 8,
        channels: 3,
        depths: vec![4, 6],
        hidden: 16,
        num_actions: 5,
    };
    let dev = Device::Cpu;
    let params = Params::init(&spec, &mut seeded_rng(12, 1), &dev).unwrap();
    let net = Network::new(&spec, &params.tensor_map(), &dev).unwrap();
    let adam = Adam::new(params.group(ParamGroup::Shared), 1e-3, 1e-5).unwrap();
    let batch = 20;
    let mut rng = Pcg64::seed_from_u64(6);
    let obs: Vec<u8> = (0..batch * spec.obs_len()).map(|_| rng.random()).collect();
    let actions: Vec<u8> = (0..batch).map(|_| rng.random_range(0..5)).collect();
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
        adam,
        obs,
        actions,
        old_log_probs,
        old_values,
        returns,
        advantages: normalize_advantages(&raw),
    }
}

/// `max |got - want| <= 1e-4 max |want|` over the tensor.
fn assert_close(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    assert!(scale > 0.0, "{what}: an all-zero gradient tests nothing");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-4 * scale,
            "{what}[{i}]: fused {g}, candle {w} (scale {scale})"
        );
    }
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn impala_ppo_gradients_and_loss_terms_match_candle_backward() {
    let c = case();
    let cfg = PpoConfig::procgen();
    let dev = Device::Cpu;
    let batch = c.actions.len();
    let actions: Vec<u32> = c.actions.iter().map(|&a| a as u32).collect();
    let mb = Minibatch {
        obs: c.net.obs_tensor(&c.obs).unwrap(),
        actions: Tensor::from_vec(actions, batch, &dev).unwrap(),
        old_log_probs: Tensor::from_slice(&c.old_log_probs, batch, &dev).unwrap(),
        old_values: Tensor::from_slice(&c.old_values, batch, &dev).unwrap(),
        advantages: Tensor::from_slice(&c.advantages, batch, &dev).unwrap(),
        returns: Tensor::from_slice(&c.returns, batch, &dev).unwrap(),
    };
    let want = ppo_loss(&c.net, &mb, &cfg).unwrap();
    let grads = want.total.backward().unwrap();

    let mut fused = FusedImpala::load(&c.spec, &c.adam).unwrap();
    let indices: Vec<u32> = (0..batch as u32).collect();
    let rows = PpoRows {
        obs: &c.obs,
        indices: &indices,
        actions: &c.actions,
        old_log_probs: &c.old_log_probs,
        old_values: &c.old_values,
        returns: &c.returns,
        advantages: &c.advantages,
    };
    let got = fused.ppo_gradients(&rows, &cfg).unwrap();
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
    for (p, var) in c.params.entries() {
        let want = values(grads.get(var.as_tensor()).unwrap());
        assert_close(fused.grad(&p.name), &want, &p.name);
    }
}

#[test]
fn impala_bc_gradients_match_candle_backward() {
    let c = case();
    let batch = c.actions.len();
    let actions: Vec<u32> = c.actions.iter().map(|&a| a as u32).collect();
    let actions = Tensor::from_vec(actions, batch, &Device::Cpu).unwrap();
    let want = bc_loss(&c.net, &c.net.obs_tensor(&c.obs).unwrap(), &actions).unwrap();
    let grads = want.backward().unwrap();
    let mut fused = FusedImpala::load(&c.spec, &c.adam).unwrap();
    let got = fused.bc_gradients(&c.obs, &c.actions).unwrap();
    let want = want.to_scalar::<f32>().unwrap();
    assert!((got - want).abs() <= 1e-5 * want.abs(), "{got} vs {want}");
    for (p, var) in c.params.entries() {
        if p.name.starts_with("critic_head.") {
            // BC does not reach the value head.
            assert!(fused.grad(&p.name).iter().all(|&g| g == 0.0), "{}", p.name);
            continue;
        }
        let want = values(grads.get(var.as_tensor()).unwrap());
        assert_close(fused.grad(&p.name), &want, &p.name);
    }
}

/// A load, a step and a store round-trip through the optimiser: the step count, and
/// parameters and moments that moved (their values are the shared Adam code's, tested
/// against candle's in `clipping_and_adam_match_the_candle_optimiser`).
#[test]
fn impala_steps_store_back_into_the_optimiser() {
    let mut c = case();
    let before: Vec<Vec<f32>> = c
        .adam
        .vars()
        .iter()
        .map(|(_, v)| values(v.as_tensor()))
        .collect();
    let mut fused = FusedImpala::load(&c.spec, &c.adam).unwrap();
    fused.bc_step(&c.obs, &c.actions).unwrap();
    fused.store(&mut c.adam).unwrap();
    assert_eq!(c.adam.step, 1);
    for (((name, var), (_, m, _)), p0) in c.adam.vars().iter().zip(c.adam.moments()).zip(&before) {
        if name.starts_with("critic_head.") {
            continue;
        }
        assert_ne!(&values(var.as_tensor()), p0, "{name} did not move");
        assert!(
            values(m).iter().any(|&x| x != 0.0),
            "{name}: first moment stayed 0"
        );
    }
}
