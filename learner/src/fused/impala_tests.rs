//! The fused IMPALA steps against candle's graph: the same loss terms and gradients.

use headstart_policy::{ModelSpec, ParamGroup};

use super::impala::FusedImpala;
use super::test_case::{Case, assert_close, assert_terms_match, values};
use super::*;
use crate::bc::bc_loss;
use crate::ppo::ppo_loss;

/// A small IMPALA network (odd and even sides, two stages), a 20-row minibatch of
/// full-range bytes, and the shared group's optimiser.
fn case() -> (Case, Adam) {
    let spec = ModelSpec::Impala {
        height: 11,
        width: 8,
        channels: 3,
        depths: vec![4, 6],
        hidden: 16,
        num_actions: 5,
    };
    let c = Case::new(spec, 12, 20, 6, 256);
    let adam = Adam::new(c.params.group(ParamGroup::Shared), 1e-3, 1e-5).unwrap();
    (c, adam)
}

#[test]
fn impala_ppo_gradients_and_loss_terms_match_candle_backward() {
    let (c, adam) = case();
    let cfg = PpoConfig::procgen();
    let want = ppo_loss(&c.net, &c.minibatch(), &cfg).unwrap();
    let grads = want.total.backward().unwrap();
    let mut fused = FusedImpala::load(&c.spec, &adam).unwrap();
    let got = fused.ppo_gradients(&c.rows(), &cfg).unwrap();
    assert_terms_match(&got, &want);
    for (p, var) in c.params.entries() {
        let want = values(grads.get(var.as_tensor()).unwrap());
        assert_close(fused.grad(&p.name), &want, &p.name, 0.0);
    }
}

#[test]
fn impala_bc_gradients_match_candle_backward() {
    let (c, adam) = case();
    let want = bc_loss(
        &c.net,
        &c.net.obs_tensor(&c.obs).unwrap(),
        &c.action_tensor(),
    )
    .unwrap();
    let grads = want.backward().unwrap();
    let mut fused = FusedImpala::load(&c.spec, &adam).unwrap();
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
        assert_close(fused.grad(&p.name), &want, &p.name, 0.0);
    }
}

/// A load, a step and a store round-trip through the optimiser: the step count, and
/// parameters and moments that moved (their values are the shared Adam code's, tested
/// against candle's in `clipping_and_adam_match_the_candle_optimiser`).
#[test]
fn impala_steps_store_back_into_the_optimiser() {
    let (c, mut adam) = case();
    let before: Vec<Vec<f32>> = adam
        .vars()
        .iter()
        .map(|(_, v)| values(v.as_tensor()))
        .collect();
    let mut fused = FusedImpala::load(&c.spec, &adam).unwrap();
    fused.bc_step(&c.obs, &c.actions).unwrap();
    fused.store(&mut adam).unwrap();
    assert_eq!(adam.step, 1);
    for (((name, var), (_, m, _)), p0) in adam.vars().iter().zip(adam.moments()).zip(&before) {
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
