//! The host path against candle's graph ([`crate::impala::Impala`] + autograd) on the same
//! parameters and inputs: outputs and every parameter's gradient.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::*;
use crate::{Network, Params};

/// An IMPALA spec of the given input size and depths (small hidden layer and action count).
fn spec(height: usize, width: usize, depths: &[usize]) -> ModelSpec {
    ModelSpec::Impala {
        height,
        width,
        channels: 3,
        depths: depths.to_vec(),
        hidden: 24,
        num_actions: 5,
    }
}

/// Every parameter uniform in `+-1/sqrt(fan_in)` (biases too, so none is 0).
fn random_params(spec: &ModelSpec, rng: &mut Pcg64) -> Params {
    let tensors: HashMap<String, Tensor> = spec
        .params()
        .into_iter()
        .map(|p| {
            let fan_in: usize = if p.shape.len() > 1 {
                p.shape[1..].iter().product()
            } else {
                9
            };
            let bound = 1.0 / (fan_in as f32).sqrt();
            let n: usize = p.shape.iter().product();
            let v: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
            let t = Tensor::from_vec(v, p.shape.as_slice(), &Device::Cpu).unwrap();
            (p.name, t)
        })
        .collect();
    Params::from_tensors(spec, &tensors, &Device::Cpu).unwrap()
}

/// `max |got - want| <= 1e-4 max |want|` (relative to the tensor's scale: single elements
/// near 0 carry the rounding of the large ones they were summed from).
fn assert_close(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    let err = got
        .iter()
        .zip(want)
        .fold(0f32, |m, (g, w)| m.max((g - w).abs()));
    assert!(
        err <= 1e-4 * scale,
        "{what}: max error {err} against scale {scale}"
    );
    assert!(scale > 0.0, "{what}: an all-zero reference tests nothing");
}

fn to_vec(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// Forward and backward of `batch` random observations through both paths.
fn check_against_candle(spec: &ModelSpec, batch: usize, seed: u64) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let params = random_params(spec, &mut rng);
    let obs: Vec<u8> = (0..batch * spec.obs_len()).map(|_| rng.random()).collect();
    let actions = spec.num_actions();
    let d_logits: Vec<f32> = (0..batch * actions)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let d_values: Vec<f32> = (0..batch).map(|_| rng.random_range(-1.0..1.0)).collect();

    let net = Network::new(spec, &params.tensor_map(), &Device::Cpu).unwrap();
    let out = net.forward(&net.obs_tensor(&obs).unwrap()).unwrap();
    let dl = Tensor::from_vec(d_logits.clone(), (batch, actions), &Device::Cpu).unwrap();
    let dv = Tensor::from_vec(d_values.clone(), batch, &Device::Cpu).unwrap();
    let loss = ((&out.logits * &dl).unwrap().sum_all().unwrap()
        + (&out.values * &dv).unwrap().sum_all().unwrap())
    .unwrap();
    let candle_grads = loss.backward().unwrap();

    let host = HostImpala::from_tensors(spec, &params.tensor_map()).unwrap();
    let mut results = Vec::new();
    for parallel in [true, false] {
        let mut work = ImpalaWork::new(parallel);
        let mut grads = host.zero_grads();
        // Twice on the same buffers: nothing may leak from one call into the next.
        for _ in 0..2 {
            host.forward(&obs, &mut work).unwrap();
            host.backward(&mut work, &d_logits, &d_values, &mut grads);
        }
        assert_close("logits", work.logits(), &to_vec(&out.logits));
        assert_close("values", work.values(), &to_vec(&out.values));
        let by_name: HashMap<String, &[f32]> = layer::names(host.geo.stages.len())
            .into_iter()
            .zip(&grads)
            .flat_map(|(l, g)| {
                [
                    (format!("{l}.weight"), &g.weight[..]),
                    (format!("{l}.bias"), &g.bias[..]),
                ]
            })
            .collect();
        assert_eq!(by_name.len(), params.entries().len());
        for (p, var) in params.entries() {
            let want = to_vec(
                candle_grads
                    .get(var.as_tensor())
                    .expect("a candle gradient"),
            );
            assert_close(&p.name, by_name[&p.name], &want);
        }
        results.push((work.logits().to_vec(), grads));
    }
    assert_eq!(
        results[0], results[1],
        "one thread or two: the same bits (the shards are fixed)"
    );
}

#[test]
fn matches_candle_on_even_and_odd_sizes() {
    // 10 -> 5 -> 3 -> 2 and 9 -> 5 -> 3 -> 2: even and odd sides at every pool.
    check_against_candle(&spec(10, 9, &[4, 6, 5]), 3, 1);
    // 7 -> 4 -> 2, 12 -> 6 -> 3; batch 1 leaves all shards but the first empty.
    check_against_candle(&spec(7, 12, &[5, 3]), 1, 2);
    check_against_candle(&spec(7, 12, &[5, 3]), 4, 3);
}

#[test]
fn matches_candle_on_the_procgen_network() {
    check_against_candle(&ModelSpec::procgen(), 3, 4);
}

#[test]
fn rejects_other_specs_and_ragged_batches() {
    let mut rng = Pcg64::seed_from_u64(5);
    let minigrid = ModelSpec::minigrid();
    let p = Params::init(&minigrid, &mut rng, &Device::Cpu).unwrap();
    assert!(matches!(
        HostImpala::from_tensors(&minigrid, &p.tensor_map()),
        Err(PolicyError::NotImpala)
    ));
    let s = spec(7, 12, &[5, 3]);
    let host = HostImpala::from_tensors(&s, &random_params(&s, &mut rng).tensor_map()).unwrap();
    let mut work = ImpalaWork::new(false);
    let ragged = vec![0u8; s.obs_len() + 1];
    assert!(matches!(
        host.forward(&ragged, &mut work),
        Err(PolicyError::ObsShape { .. })
    ));
}
