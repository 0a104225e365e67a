//! PPO loss, GAE, grad clipping, Adam and the BC loss on fixed tensors, against float64 values
//! computed independently by `scripts/python/learner_reference.py` (numpy).
//!
//! Scheme: the script's output is committed as `fixtures/learner_reference.json` and these tests
//! read it (no Python needed). `fixture_matches_a_fresh_numpy_run` re-runs the script and checks
//! it reproduces the committed file, so the fixture cannot silently drift from the script; it
//! needs the project venv (`HEADSTART_PYTHON`, default `<root>/.venv/bin/python`) and fails with
//! a pointer to `scripts/setup.sh` when it is missing.

use std::collections::HashMap;
use std::path::PathBuf;

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var};
use headstart_learner::PpoConfig;
use headstart_learner::adam::Adam;
use headstart_learner::bc::bc_loss;
use headstart_learner::gae::{GaeInput, compute_gae};
use headstart_learner::grad::clip_grad_norm;
use headstart_learner::ppo::{Minibatch, normalize_advantages, ppo_loss};
use headstart_policy::{ModelSpec, Network};
use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn fixture() -> Value {
    let path = root().join("learner/tests/fixtures/learner_reference.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}
fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}
fn bools(v: &Value) -> Vec<bool> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_bool().unwrap())
        .collect()
}

fn close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol * (1.0 + want.abs()),
        "{what}: got {got}, numpy {want}"
    );
}

fn ppo_case() -> (Network, Minibatch, Value, Vec<(String, Var)>) {
    let f = fixture();
    let p = &f["ppo"];
    let dev = Device::Cpu;
    let (obs_len, hidden, num_actions) = (
        p["obs_len"].as_u64().unwrap() as usize,
        p["hidden"].as_u64().unwrap() as usize,
        p["num_actions"].as_u64().unwrap() as usize,
    );
    let spec = ModelSpec::MinigridMlp {
        obs_len,
        hidden,
        num_actions,
    };
    let mut tensors = HashMap::new();
    let mut vars = Vec::new();
    for ps in spec.params() {
        let vals = f32s(&p["params"][&ps.name]);
        let var =
            Var::from_tensor(&Tensor::from_vec(vals, ps.shape.as_slice(), &dev).unwrap()).unwrap();
        tensors.insert(ps.name.clone(), var.as_tensor().clone());
        vars.push((ps.name.clone(), var));
    }
    let net = Network::new(&spec, &tensors, &dev).unwrap();
    let obs: Vec<u8> = p["obs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u8)
        .collect();
    let b = p["actions"].as_array().unwrap().len();
    let actions: Vec<u32> = p["actions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u32)
        .collect();
    let adv = normalize_advantages(&f32s(&p["advantages"]));
    let mb = Minibatch {
        obs: net.obs_tensor(&obs).unwrap(),
        actions: Tensor::from_vec(actions, b, &dev).unwrap(),
        old_log_probs: Tensor::from_vec(f32s(&p["old_log_probs"]), b, &dev).unwrap(),
        old_values: Tensor::from_vec(f32s(&p["old_values"]), b, &dev).unwrap(),
        advantages: Tensor::from_vec(adv, b, &dev).unwrap(),
        returns: Tensor::from_vec(f32s(&p["returns"]), b, &dev).unwrap(),
    };
    (net, mb, p["expected"].clone(), vars)
}

#[test]
fn ppo_loss_matches_numpy() {
    let (net, mb, want, _) = ppo_case();
    let got_adv: Vec<f32> = mb.advantages.to_vec1().unwrap();
    for (g, w) in got_adv.iter().zip(f64s(&want["normalized_advantages"])) {
        close(*g as f64, w, 1e-5, "normalised advantage");
    }
    let loss = ppo_loss(&net, &mb, &PpoConfig::minigrid()).unwrap();
    close(
        loss.policy_loss as f64,
        want["policy_loss"].as_f64().unwrap(),
        1e-5,
        "policy_loss",
    );
    close(
        loss.value_loss as f64,
        want["value_loss"].as_f64().unwrap(),
        1e-5,
        "value_loss",
    );
    close(
        loss.entropy as f64,
        want["entropy"].as_f64().unwrap(),
        1e-5,
        "entropy",
    );
    close(
        loss.approx_kl as f64,
        want["approx_kl"].as_f64().unwrap(),
        1e-4,
        "approx_kl",
    );
    close(
        loss.clipfrac as f64,
        want["clipfrac"].as_f64().unwrap(),
        0.0,
        "clipfrac",
    );
    let total: f32 = loss.total.to_scalar().unwrap();
    close(total as f64, want["total"].as_f64().unwrap(), 1e-5, "total");
    // The fixture exercises both clipping branches.
    assert!(want["values_clipped"].as_u64().unwrap() > 0);
    assert!(want["clipfrac"].as_f64().unwrap() > 0.0 && want["clipfrac"].as_f64().unwrap() < 1.0);
}

#[test]
fn ppo_gradients_match_numpy_finite_differences() {
    let (net, mb, want, vars) = ppo_case();
    let loss = ppo_loss(&net, &mb, &PpoConfig::minigrid()).unwrap();
    let grads = loss.total.backward().unwrap();
    let mut checked = 0;
    for (name, var) in &vars {
        let got: Vec<f32> = grads
            .get(var.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let fd = f64s(&want["grads"][name]);
        assert_eq!(got.len(), fd.len(), "{name}");
        for (i, (g, w)) in got.iter().zip(&fd).enumerate() {
            // f32 autograd against f64 central differences (h = 1e-6).
            assert!(
                (*g as f64 - w).abs() <= 2e-5 + 1e-4 * w.abs(),
                "d loss / d {name}[{i}]: {g} vs numpy {w}"
            );
            checked += 1;
        }
    }
    assert_eq!(
        checked, 160,
        "every parameter of the 6-5-5-4 / 6-5-5-1 nets"
    );
}

#[test]
fn bc_loss_matches_numpy() {
    let (net, mb, want, _) = ppo_case();
    let loss: f32 = bc_loss(&net, &mb.obs, &mb.actions)
        .unwrap()
        .to_scalar()
        .unwrap();
    close(
        loss as f64,
        want["bc_loss"].as_f64().unwrap(),
        1e-5,
        "bc_loss",
    );
}

#[test]
fn gae_matches_numpy_with_and_without_timeout_bootstrap() {
    let f = fixture();
    let g = &f["gae"];
    let (rewards, values, tv, lv) = (
        f32s(&g["rewards"]),
        f32s(&g["values"]),
        f32s(&g["truncation_values"]),
        f32s(&g["last_values"]),
    );
    let (term, trunc) = (bools(&g["terminated"]), bools(&g["truncated"]));
    for flag in [false, true] {
        let (adv, ret) = compute_gae(&GaeInput {
            num_envs: g["num_envs"].as_u64().unwrap() as usize,
            rewards: &rewards,
            values: &values,
            terminated: &term,
            truncated: &trunc,
            truncation_values: &tv,
            last_values: &lv,
            gamma: 0.99,
            lambda: 0.95,
            bootstrap_on_timeout: flag,
        });
        let want_adv = f64s(&g[format!("advantages_bootstrap_{flag}")]);
        let want_ret = f64s(&g[format!("returns_bootstrap_{flag}")]);
        for i in 0..adv.len() {
            close(
                adv[i] as f64,
                want_adv[i],
                1e-5,
                &format!("advantage[{i}] bootstrap={flag}"),
            );
            close(
                ret[i] as f64,
                want_ret[i],
                1e-5,
                &format!("return[{i}] bootstrap={flag}"),
            );
        }
    }
    // The switch matters exactly at truncated steps (and the steps before them in the episode).
    let a = f64s(&g["advantages_bootstrap_false"]);
    let b = f64s(&g["advantages_bootstrap_true"]);
    assert!(a.iter().zip(&b).any(|(x, y)| (x - y).abs() > 1e-3));
}

fn grads_for(vars: &[(String, Var)], values: &[Vec<f32>]) -> GradStore {
    // A GradStore holding exactly the given gradients: backward of sum(var * const).
    let mut loss: Option<Tensor> = None;
    for ((_, v), g) in vars.iter().zip(values) {
        let c = Tensor::from_vec(g.clone(), v.dims(), &Device::Cpu).unwrap();
        let term = (v.as_tensor() * c).unwrap().sum_all().unwrap();
        loss = Some(match loss {
            None => term,
            Some(l) => (l + term).unwrap(),
        });
    }
    loss.unwrap().backward().unwrap()
}

#[test]
fn grad_clipping_and_adam_match_numpy() {
    let f = fixture();
    let o = &f["optim"];
    let shapes: [&[usize]; 2] = [&[5], &[2, 3]];
    let p0: Vec<Vec<f32>> = o["p0"].as_array().unwrap().iter().map(f32s).collect();
    let vars: Vec<(String, Var)> = p0
        .iter()
        .zip(shapes)
        .enumerate()
        .map(|(i, (v, s))| {
            (
                format!("p{i}"),
                Var::from_tensor(&Tensor::from_vec(v.clone(), s, &Device::Cpu).unwrap()).unwrap(),
            )
        })
        .collect();
    let g1: Vec<Vec<f32>> = o["g1"].as_array().unwrap().iter().map(f32s).collect();
    let g2: Vec<Vec<f32>> = o["g2"].as_array().unwrap().iter().map(f32s).collect();

    let mut grads = grads_for(&vars, &g1);
    let norm = clip_grad_norm(&vars, &mut grads, o["max_norm"].as_f64().unwrap()).unwrap();
    close(norm, o["norm_before"].as_f64().unwrap(), 1e-6, "grad norm");
    for ((_, v), want) in vars.iter().zip(o["clipped_g1"].as_array().unwrap()) {
        let got: Vec<f32> = grads
            .get(v.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (g, w) in got.iter().zip(f64s(want)) {
            close(*g as f64, w, 1e-6, "clipped gradient");
        }
    }

    let mut adam = Adam::new(
        vars.clone(),
        o["lr"].as_f64().unwrap(),
        o["eps"].as_f64().unwrap(),
    )
    .unwrap();
    adam.step(&grads).unwrap();
    adam.step(&grads_for(&vars, &g2)).unwrap();
    for ((_, v), want) in vars.iter().zip(o["p2"].as_array().unwrap()) {
        let got: Vec<f32> = v.flatten_all().unwrap().to_vec1().unwrap();
        for (g, w) in got.iter().zip(f64s(want)) {
            close(*g as f64, w, 1e-5, "parameter after two Adam steps");
        }
    }
}

#[test]
fn clipping_leaves_small_gradients_alone() {
    let var =
        Var::from_tensor(&Tensor::from_vec(vec![1f32, 2.0], 2, &Device::Cpu).unwrap()).unwrap();
    let vars = vec![("x".to_string(), var)];
    let mut grads = grads_for(&vars, &[vec![0.03, 0.04]]);
    let norm = clip_grad_norm(&vars, &mut grads, 0.5).unwrap();
    close(norm, 0.05, 1e-6, "norm");
    let g: Vec<f32> = grads.get(vars[0].1.as_tensor()).unwrap().to_vec1().unwrap();
    assert_eq!(g, vec![0.03, 0.04]);
}

#[test]
fn fixture_matches_a_fresh_numpy_run() {
    let python = std::env::var("HEADSTART_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root().join(".venv/bin/python"));
    assert!(
        python.exists(),
        "numpy interpreter {} not found: run scripts/setup.sh (or set HEADSTART_PYTHON)",
        python.display()
    );
    let out = std::env::temp_dir().join(format!("learner_reference_{}.json", std::process::id()));
    let status = std::process::Command::new(&python)
        .arg(root().join("scripts/python/learner_reference.py"))
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success(), "learner_reference.py failed");
    let fresh: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    std::fs::remove_file(&out).ok();
    // Not bit-exact: numpy's BLAS kernels differ between CPUs, and the finite-difference
    // gradients magnify their last-bit differences to ~1e-10. Stale means off by far more
    // than that (the Rust tests above compare against the fixture at 1e-4..1e-6).
    if let Some(path) = first_difference(&fresh, &fixture(), 1e-7, "") {
        panic!("committed fixture is stale at {path}: rerun scripts/python/learner_reference.py");
    }
}

/// Where two JSON trees differ: structure, strings and flags exactly, numbers within a
/// relative tolerance (absolute near zero).
fn first_difference(a: &Value, b: &Value, tol: f64, path: &str) -> Option<String> {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            let scale = x.abs().max(y.abs()).max(1.0);
            ((x - y).abs() > tol * scale).then(|| format!("{path}: {x} vs {y}"))
        }
        (Value::Array(xs), Value::Array(ys)) => {
            if xs.len() != ys.len() {
                return Some(format!("{path}: length {} vs {}", xs.len(), ys.len()));
            }
            xs.iter()
                .zip(ys)
                .enumerate()
                .find_map(|(i, (x, y))| first_difference(x, y, tol, &format!("{path}[{i}]")))
        }
        (Value::Object(xs), Value::Object(ys)) => {
            if xs.len() != ys.len() || xs.keys().any(|k| !ys.contains_key(k)) {
                return Some(format!("{path}: keys differ"));
            }
            xs.iter()
                .find_map(|(k, x)| first_difference(x, &ys[k], tol, &format!("{path}/{k}")))
        }
        (x, y) => (x != y).then(|| format!("{path}: {x} vs {y}")),
    }
}
