//! Networks: parameter counts as the paper, forward shapes, the max-pool workaround against a
//! brute-force reference (and that its backward runs), seeded init reproducibility.

use candle_core::{Device, Tensor, Var};
use headstart_policy::impala::max_pool_3x3_s2_p1;
use headstart_policy::{ModelSpec, Network, ParamGroup, Params};
use rand::SeedableRng;
use rand_pcg::Pcg64;

#[test]
fn minigrid_param_counts_match_the_paper() {
    let spec = ModelSpec::minigrid();
    let count = |g: ParamGroup| -> usize {
        spec.params()
            .iter()
            .filter(|p| p.group == g)
            .map(|p| p.shape.iter().product::<usize>())
            .sum()
    };
    assert_eq!(count(ParamGroup::Actor), 14_087);
    assert_eq!(count(ParamGroup::Critic), 13_697);
    assert_eq!(spec.num_params(), 27_784);
}

#[test]
fn impala_param_count_is_about_626k() {
    // conv 3->16 (448) + 4 res convs 16 (9,280) + conv 16->32 (4,640) + 4 res convs 32 (36,992)
    // + conv 32->32 (9,248) + 4 res convs 32 (36,992) + fc 2048->256 (524,544) + heads (3,855 + 257).
    assert_eq!(ModelSpec::procgen().num_params(), 626_256);
}

#[test]
fn minigrid_forward_shapes_and_seeded_init() {
    let dev = Device::Cpu;
    let spec = ModelSpec::minigrid();
    let a = Params::init(&spec, &mut Pcg64::seed_from_u64(5), &dev).unwrap();
    let b = Params::init(&spec, &mut Pcg64::seed_from_u64(5), &dev).unwrap();
    let net = Network::new(&spec, &a.tensor_map(), &dev).unwrap();
    let obs: Vec<u8> = (0..3 * 147).map(|i| (i % 11) as u8).collect();
    let x = net.obs_tensor(&obs).unwrap();
    let out = net.forward(&x).unwrap();
    assert_eq!(out.logits.dims(), &[3, 7]);
    assert_eq!(out.values.dims(), &[3]);
    // Biases start at zero; same seed gives the same bits.
    for ((pa, va), (_, vb)) in a.entries().iter().zip(b.entries()) {
        let x: Vec<f32> = va.flatten_all().unwrap().to_vec1().unwrap();
        let y: Vec<f32> = vb.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(x, y, "{}", pa.name);
        if pa.name.ends_with("bias") {
            assert!(x.iter().all(|&v| v == 0.0), "{} should be zero", pa.name);
        }
    }
    // A wrong-sized batch is a typed error, not a panic.
    assert!(net.obs_tensor(&obs[..100]).is_err());
}

/// Brute-force 3x3/2 pad-1 max-pool with -inf padding (PyTorch's semantics).
fn reference_pool(x: &[f32], c: usize, h: usize, w: usize) -> Vec<f32> {
    let (oh, ow) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
    let mut out = vec![f32::NEG_INFINITY; c * oh * ow];
    for ch in 0..c {
        for i in 0..oh {
            for j in 0..ow {
                for di in 0..3 {
                    for dj in 0..3 {
                        let (y, xx) = ((2 * i + di) as isize - 1, (2 * j + dj) as isize - 1);
                        if y >= 0 && xx >= 0 && (y as usize) < h && (xx as usize) < w {
                            let v = x[(ch * h + y as usize) * w + xx as usize];
                            let o = &mut out[(ch * oh + i) * ow + j];
                            *o = o.max(v);
                        }
                    }
                }
            }
        }
    }
    out
}

#[test]
fn max_pool_matches_minus_inf_padding_on_even_and_odd_sizes() {
    let mut rng = Pcg64::seed_from_u64(11);
    for (h, w) in [(8, 8), (7, 5), (16, 16)] {
        let vals: Vec<f32> = (0..2 * h * w)
            .map(|_| rand::Rng::random_range(&mut rng, -3.0f32..3.0))
            .collect();
        let x = Tensor::from_vec(vals.clone(), (1, 2, h, w), &Device::Cpu).unwrap();
        let got: Vec<f32> = max_pool_3x3_s2_p1(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(got, reference_pool(&vals, 2, h, w), "size {h}x{w}");
    }
}

#[test]
fn max_pool_backward_routes_the_gradient_to_the_maxima() {
    // One channel 4x4 with distinct values: the gradient of sum(pool(x)) is the count of
    // windows each element is the max of.
    let vals: Vec<f32> = (0..16).map(|i| ((i * 7) % 16) as f32).collect();
    let x = Var::from_tensor(&Tensor::from_vec(vals.clone(), (1, 1, 4, 4), &Device::Cpu).unwrap())
        .unwrap();
    let y = max_pool_3x3_s2_p1(x.as_tensor())
        .unwrap()
        .sum_all()
        .unwrap();
    let grads = y.backward().unwrap();
    let g: Vec<f32> = grads
        .get(x.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let mut want = vec![0f32; 16];
    for i in 0..2 {
        for j in 0..2 {
            let mut best = (f32::NEG_INFINITY, 0);
            for di in 0..3 {
                for dj in 0..3 {
                    let (yy, xx) = ((2 * i + di) as isize - 1, (2 * j + dj) as isize - 1);
                    if (0..4).contains(&yy) && (0..4).contains(&xx) {
                        let k = (yy * 4 + xx) as usize;
                        if vals[k] > best.0 {
                            best = (vals[k], k);
                        }
                    }
                }
            }
            want[best.1] += 1.0;
        }
    }
    assert_eq!(g, want);
}

#[test]
fn impala_forward_and_backward_run_at_small_batch() {
    let dev = Device::Cpu;
    let spec = ModelSpec::procgen();
    let params = Params::init(&spec, &mut Pcg64::seed_from_u64(1), &dev).unwrap();
    let net = Network::new(&spec, &params.tensor_map(), &dev).unwrap();
    let obs: Vec<u8> = (0..2 * 64 * 64 * 3).map(|i| (i * 31 % 256) as u8).collect();
    let out = net.forward(&net.obs_tensor(&obs).unwrap()).unwrap();
    assert_eq!(out.logits.dims(), &[2, 15]);
    assert_eq!(out.values.dims(), &[2]);
    let loss = (out.logits.sum_all().unwrap() + out.values.sum_all().unwrap()).unwrap();
    let grads = loss.backward().unwrap();
    for (p, v) in params.entries() {
        let g = grads
            .get(v.as_tensor())
            .unwrap_or_else(|| panic!("no gradient for {}", p.name));
        let norm: f32 = g.sqr().unwrap().sum_all().unwrap().to_scalar().unwrap();
        assert!(
            norm.is_finite() && norm > 0.0,
            "{} gradient norm {norm}",
            p.name
        );
    }
}

#[test]
fn im2col_conv_matches_candle_conv2d_forward_and_backward() {
    use candle_core::Module;
    use candle_nn::{Conv2d, Conv2dConfig};
    use headstart_policy::impala::Conv3x3;
    let dev = Device::Cpu;
    let mut rng = Pcg64::seed_from_u64(21);
    let mut rand_vec = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|_| rand::Rng::random_range(&mut rng, -1.0f32..1.0))
            .collect()
    };
    let (b, cin, cout, h, w) = (2, 3, 4, 6, 5);
    let x = Var::from_tensor(
        &Tensor::from_vec(rand_vec(b * cin * h * w), (b, cin, h, w), &dev).unwrap(),
    )
    .unwrap();
    let wt = Var::from_tensor(
        &Tensor::from_vec(rand_vec(cout * cin * 9), (cout, cin, 3, 3), &dev).unwrap(),
    )
    .unwrap();
    let bias = Var::from_tensor(&Tensor::from_vec(rand_vec(cout), cout, &dev).unwrap()).unwrap();
    // Weights on the output so the gradient is not uniform.
    let mix = Tensor::from_vec(rand_vec(b * cout * h * w), (b, cout, h, w), &dev).unwrap();

    let ours = Conv3x3::new(wt.as_tensor().clone(), bias.as_tensor().clone())
        .forward(x.as_tensor())
        .unwrap();
    let cfg = Conv2dConfig {
        padding: 1,
        ..Default::default()
    };
    let theirs = Conv2d::new(wt.as_tensor().clone(), Some(bias.as_tensor().clone()), cfg)
        .forward(x.as_tensor())
        .unwrap();
    let flat = |t: &Tensor| -> Vec<f32> { t.flatten_all().unwrap().to_vec1().unwrap() };
    for (a, c) in flat(&ours).iter().zip(flat(&theirs)) {
        assert!((a - c).abs() < 1e-5, "forward {a} vs {c}");
    }
    let ga = (ours * &mix)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    let gb = (theirs * &mix)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    for v in [&x, &wt, &bias] {
        let (a, c) = (
            flat(ga.get(v.as_tensor()).unwrap()),
            flat(gb.get(v.as_tensor()).unwrap()),
        );
        for (p, q) in a.iter().zip(&c) {
            assert!((p - q).abs() < 1e-4, "gradient {p} vs {q}");
        }
    }
}

/// `Network::for_inference` (host copies of the MiniGrid MLPs) computes what candle's
/// forward pass computes, to float rounding, and acts the same.
#[test]
fn host_inference_matches_the_candle_forward_pass() {
    use headstart_policy::slot_rng;
    use rand::Rng;

    let spec = ModelSpec::minigrid();
    let dev = Device::Cpu;
    let params = Params::init(&spec, &mut Pcg64::seed_from_u64(8), &dev).unwrap();
    let candle = Network::new(&spec, &params.tensor_map(), &dev).unwrap();
    let host = Network::for_inference(&spec, &params.tensor_map(), &dev).unwrap();
    let mut rng = Pcg64::seed_from_u64(9);
    let batch = 37;
    let obs: Vec<u8> = (0..batch * spec.obs_len())
        .map(|_| rng.random_range(0..11))
        .collect();
    let mut rngs_a: Vec<_> = (0..batch as u32).map(|s| slot_rng(1, s)).collect();
    let mut rngs_b = rngs_a.clone();
    let a = candle.act_per_slot(&obs, &mut rngs_a).unwrap();
    let b = host.act_per_slot(&obs, &mut rngs_b).unwrap();
    for (x, y) in a
        .values
        .iter()
        .zip(&b.values)
        .chain(a.log_probs.iter().zip(&b.log_probs))
    {
        assert!((x - y).abs() <= 1e-5 * x.abs().max(1.0), "{x} vs {y}");
    }
    assert_eq!(a.actions, b.actions);
    assert_eq!(host.values(&obs).unwrap(), b.values);
    // Bad shapes are the same error on both paths.
    assert!(host.values(&obs[1..]).is_err());
    assert!(host.act_per_slot(&[], &mut rngs_b).is_err());
    // Later changes to the tensors do not reach the copies.
    let before = host.values(&obs).unwrap();
    params
        .assign(
            &Params::init(&spec, &mut Pcg64::seed_from_u64(10), &dev)
                .unwrap()
                .tensor_map(),
        )
        .unwrap();
    assert_eq!(host.values(&obs).unwrap(), before);
    assert_ne!(candle.values(&obs).unwrap(), before);
}
