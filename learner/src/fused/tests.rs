//! The fused path against candle's graph: same gradients, same clip + Adam, same updates.

use candle_core::{Device, Tensor};
use headstart_policy::{ModelSpec, ParamGroup};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::test_case::{Case, assert_terms_match, values};
use super::*;
use crate::bc::bc_loss;
use crate::grad::clip_grad_norm;
use crate::ppo::ppo_loss;

/// A MiniGrid network, a 96-row minibatch of MiniGrid-sized codes, one optimiser per group.
fn case() -> (Case, Vec<(ParamGroup, Adam)>) {
    let c = Case::new(ModelSpec::minigrid(), 11, 96, 5, 11);
    let optims = c
        .spec
        .groups()
        .into_iter()
        .map(|g| (g, Adam::new(c.params.group(g), 1e-3, 1e-5).unwrap()))
        .collect();
    (c, optims)
}

/// [`super::test_case::assert_close`] with a floor: some MLP gradients are all but zero.
fn assert_close(got: &[f32], want: &[f32], what: &str) {
    super::test_case::assert_close(got, want, what, 1e-3);
}

#[test]
fn ppo_gradients_and_loss_terms_match_candle_backward() {
    let (c, optims) = case();
    let cfg = PpoConfig::minigrid();
    let want = ppo_loss(&c.net, &c.minibatch(), &cfg).unwrap();
    let grads = want.total.backward().unwrap();
    let mut fused = FusedMlps::load(&optims).unwrap();
    let got = fused.ppo_gradients(&c.rows(), &cfg);
    assert_terms_match(&got, &want);
    for (p, var) in c.params.entries() {
        let want = values(grads.get(var.as_tensor()).unwrap());
        assert_close(fused.net_mut(&p.name).grad_mut(&p.name), &want, &p.name);
    }
}

#[test]
fn bc_gradients_match_candle_backward() {
    let (c, optims) = case();
    let want = bc_loss(
        &c.net,
        &c.net.obs_tensor(&c.obs).unwrap(),
        &c.action_tensor(),
    )
    .unwrap();
    let grads = want.backward().unwrap();
    let mut fused = FusedMlps::load(&optims).unwrap();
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
    let (_, mut optims) = case();
    let mut fused = FusedMlps::load(&optims).unwrap();
    let max_norm = 0.05; // small enough that every step clips
    for step in 0..3 {
        let mut rng = Pcg64::seed_from_u64(100 + step);
        for (group, adam) in optims.iter_mut() {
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
    let candle_state: Vec<State> = optims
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
    fused.store(&mut optims).unwrap();
    for (_, adam) in &optims {
        assert_eq!(adam.step, 3);
        for ((name, var), (_, m, v)) in adam.vars().iter().zip(adam.moments()) {
            let (_, p0, m0, v0) = candle_state.iter().find(|s| &s.0 == name).unwrap();
            assert_close(&values(var.as_tensor()), p0, name);
            assert_close(&values(m), m0, name);
            assert_close(&values(v), v0, name);
        }
    }
}
