//! The fused path against candle's graph: same gradients, same clip + Adam, same updates.

use candle_core::{D, Device, Tensor};
use candle_nn::ops::log_softmax;
use headstart_policy::{ModelSpec, Network, ParamGroup, Params};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::*;
use crate::bc::bc_loss;
use crate::grad::clip_grad_norm;
use crate::learner::seeded_rng;
use crate::ppo::{Minibatch, normalize_advantages, ppo_loss};

struct Case {
    params: Params,
    net: Network,
    optims: Vec<(ParamGroup, Adam)>,
    obs: Vec<u8>,
    actions: Vec<u8>,
    old_log_probs: Vec<f32>,
    old_values: Vec<f32>,
    returns: Vec<f32>,
    advantages: Vec<f32>,
}

/// A MiniGrid network and a 96-row minibatch whose old log-probs and values are the current
/// ones moved by up to +-0.5, so rows fall on both sides of both clips.
fn case() -> Case {
    let spec = ModelSpec::minigrid();
    let dev = Device::Cpu;
    let params = Params::init(&spec, &mut seeded_rng(11, 1), &dev).unwrap();
    let net = Network::new(&spec, &params.tensor_map(), &dev).unwrap();
    let optims = spec
        .groups()
        .into_iter()
        .map(|g| (g, Adam::new(params.group(g), 1e-3, 1e-5).unwrap()))
        .collect();
    let batch = 96;
    let mut rng = Pcg64::seed_from_u64(5);
    let obs: Vec<u8> = (0..batch * spec.obs_len())
        .map(|_| rng.random_range(0..11))
        .collect();
    let actions: Vec<u8> = (0..batch).map(|_| rng.random_range(0..7)).collect();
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
        params,
        net,
        optims,
        obs,
        actions,
        old_log_probs,
        old_values,
        returns,
        advantages: normalize_advantages(&raw),
    }
}

fn assert_close(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-3);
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
fn ppo_gradients_and_loss_terms_match_candle_backward() {
    let c = case();
    let cfg = PpoConfig::minigrid();
    let dev = Device::Cpu;
    let batch = c.actions.len();
    let mb = Minibatch {
        obs: c.net.obs_tensor(&c.obs).unwrap(),
        actions: Tensor::from_vec(
            c.actions.iter().map(|&a| a as u32).collect::<Vec<_>>(),
            batch,
            &dev,
        )
        .unwrap(),
        old_log_probs: Tensor::from_slice(&c.old_log_probs, batch, &dev).unwrap(),
        old_values: Tensor::from_slice(&c.old_values, batch, &dev).unwrap(),
        advantages: Tensor::from_slice(&c.advantages, batch, &dev).unwrap(),
        returns: Tensor::from_slice(&c.returns, batch, &dev).unwrap(),
    };
    let want = ppo_loss(&c.net, &mb, &cfg).unwrap();
    let grads = want.total.backward().unwrap();

    let mut fused = FusedMlps::load(&c.optims).unwrap();
    let indices: Vec<u32> = (0..batch as u32).collect();
    let got = fused.ppo_gradients(
        &PpoRows {
            obs: &c.obs,
            indices: &indices,
            actions: &c.actions,
            old_log_probs: &c.old_log_probs,
            old_values: &c.old_values,
            returns: &c.returns,
            advantages: &c.advantages,
        },
        &cfg,
    );
    // Both clips are exercised on both sides.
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
        assert_close(fused.net_mut(&p.name).grad_mut(&p.name), &want, &p.name);
    }
}

#[test]
fn bc_gradients_match_candle_backward() {
    let c = case();
    let batch = c.actions.len();
    let actions = Tensor::from_vec(
        c.actions.iter().map(|&a| a as u32).collect::<Vec<_>>(),
        batch,
        &Device::Cpu,
    )
    .unwrap();
    let want = bc_loss(&c.net, &c.net.obs_tensor(&c.obs).unwrap(), &actions).unwrap();
    let grads = want.backward().unwrap();
    let mut fused = FusedMlps::load(&c.optims).unwrap();
    let got = fused.bc_gradients(&c.obs, &c.actions);
    let want = want.to_scalar::<f32>().unwrap();
    assert!((got - want).abs() <= 1e-5 * want.abs(), "{got} vs {want}");
    for (p, var) in c.params.entries() {
        if p.name.starts_with("actor.") {
            let want = values(grads.get(var.as_tensor()).unwrap());
            assert_close(fused.net_mut(&p.name).grad_mut(&p.name), &want, &p.name);
        }
    }
}

/// Given the same gradients, clipping and three Adam steps land on the same parameters and
/// moments as `clip_grad_norm` + `Adam::step` (up to the rounding of the norm's f32 sum).
#[test]
fn clipping_and_adam_match_the_candle_optimiser() {
    let mut c = case();
    let mut fused = FusedMlps::load(&c.optims).unwrap();
    let max_norm = 0.05; // small enough that every step clips
    for step in 0..3 {
        let mut rng = Pcg64::seed_from_u64(100 + step);
        for (group, adam) in c.optims.iter_mut() {
            let vars = adam.vars().to_vec();
            let mut store = {
                // Any GradStore holding the vars: the backward of sum(var * 0).
                let zero = vars
                    .iter()
                    .map(|(_, v)| (v.as_tensor() * 0.0).unwrap().sum_all().unwrap())
                    .reduce(|a, b| (a + b).unwrap())
                    .unwrap();
                zero.backward().unwrap()
            };
            for (name, var) in &vars {
                let g: Vec<f32> = (0..var.elem_count())
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                let net = if *group == ParamGroup::Actor {
                    &mut fused.actor.net
                } else {
                    &mut fused.critic.net
                };
                *net.grad_mut(name) = g.clone();
                store.insert(
                    var.as_tensor(),
                    Tensor::from_vec(g, var.shape().clone(), &Device::Cpu).unwrap(),
                );
            }
            let norm = clip_grad_norm(&vars, &mut store, max_norm).unwrap();
            let net = if *group == ParamGroup::Actor {
                &mut fused.actor.net
            } else {
                &mut fused.critic.net
            };
            let fused_norm = net.clip_grad_norm(max_norm);
            assert!(
                (norm - fused_norm).abs() <= 1e-5 * norm,
                "{norm} vs {fused_norm}"
            );
            net.adam_step();
            adam.step(&store).unwrap();
        }
    }
    // (name, parameter, first moment, second moment) after the candle steps.
    type State = (String, Vec<f32>, Vec<f32>, Vec<f32>);
    let candle_state: Vec<State> = c
        .optims
        .iter()
        .flat_map(|(_, adam)| {
            adam.vars()
                .iter()
                .zip(adam.moments())
                .map(|((n, var), (_, m, v))| {
                    (n.clone(), values(var.as_tensor()), values(m), values(v))
                })
                .collect::<Vec<_>>()
        })
        .collect();
    // Store the fused state into the same optimisers and read it back.
    fused.store(&mut c.optims).unwrap();
    for (_, adam) in &c.optims {
        assert_eq!(adam.step, 3);
        for ((name, var), (_, m, v)) in adam.vars().iter().zip(adam.moments()) {
            let (_, p0, m0, v0) = candle_state.iter().find(|s| &s.0 == name).unwrap();
            assert_close(&values(var.as_tensor()), p0, name);
            assert_close(&values(m), m0, name);
            assert_close(&values(v), v0, name);
        }
    }
}
