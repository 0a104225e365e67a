//! `headstart bench learner`: times one MiniGrid PPO update (2048 steps, 4 epochs x 4
//! minibatches), one BC step (256 rows) and the IMPALA forward+backward at batch 256, on
//! synthetic inputs from a seeded RNG (the timings do not depend on the values). Prints one
//! JSON object; `benches/learner_torch.py` does the same computation in PyTorch.
//! `--candle-path` times the MiniGrid parts through candle's graph instead of the learner's
//! fused CPU path. IMPALA is timed both through candle's graph and through the host path
//! (`headstart_policy::host_impala`), with the FLOPs of one pass and the machine's `gemm`
//! peak (one large square product per thread) beside them.

use std::time::Instant;

use anyhow::Context;
use clap::Args;
use headstart_learner::{
    Backend, BcConfig, DemoRows, Learner, LearnerConfig, PpoConfig, Rollout, seeded_rng,
};
use headstart_policy::host_impala::{HostImpala, ImpalaWork};
use headstart_policy::{ModelSpec, Network, Params};
use rand::Rng;
use rand_pcg::Pcg64;

use super::{bad_input, progress};

#[derive(Args, Debug)]
pub struct LearnerBenchArgs {
    /// Print JSON (the only output format; accepted for symmetry with the other benches).
    #[arg(long)]
    pub json: bool,
    /// Timed PPO updates (after 2 warm-up updates).
    #[arg(long, default_value_t = 15)]
    pub ppo_iters: usize,
    /// Timed BC steps (after 20 warm-up steps).
    #[arg(long, default_value_t = 200)]
    pub bc_iters: usize,
    /// Timed IMPALA forward+backward passes (after 1 warm-up); 0 skips it.
    #[arg(long, default_value_t = 3)]
    pub impala_iters: usize,
    /// IMPALA batch size.
    #[arg(long, default_value_t = 256)]
    pub impala_batch: usize,
    /// Run the MiniGrid PPO update and BC step through candle's graph instead of the
    /// learner's fused CPU path (to compare the two).
    #[arg(long)]
    pub candle_path: bool,
    /// Device: cpu, cuda or cuda:N (a CUDA device needs a `--features cuda` build).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// Milliseconds per iteration: median, min, max.
fn summary(mut ms: Vec<f64>) -> serde_json::Value {
    ms.sort_by(f64::total_cmp);
    let median = if ms.is_empty() {
        f64::NAN
    } else {
        ms[ms.len() / 2]
    };
    serde_json::json!({
        "median_ms": median,
        "min_ms": ms.first().copied(),
        "max_ms": ms.last().copied(),
        "iters": ms.len(),
    })
}

fn time<F: FnMut() -> anyhow::Result<()>>(
    what: &str,
    warmup: usize,
    iters: usize,
    mut f: F,
) -> anyhow::Result<Vec<f64>> {
    let _bar = progress::start(
        &format!("bench learner: {what}"),
        (warmup + iters) as u64,
        "iters",
    );
    for done in 0..warmup {
        f()?;
        progress::set(done as u64 + 1, "warm-up");
    }
    let mut out = Vec::with_capacity(iters);
    for done in 0..iters {
        let t = Instant::now();
        f()?;
        out.push(t.elapsed().as_secs_f64() * 1e3);
        progress::set(
            (warmup + done) as u64 + 1,
            format!("last {:.1} ms", out[done]),
        );
    }
    Ok(out)
}

/// A 2048-step single-env MiniGrid-shaped rollout: obs codes 0..=10, uniform actions.
fn synthetic_rollout(rng: &mut Pcg64, steps: usize) -> Rollout {
    let obs: Vec<u8> = (0..steps * 147)
        .map(|_| rng.random_range(0..11u8))
        .collect();
    let actions: Vec<u8> = (0..steps).map(|_| rng.random_range(0..7u8)).collect();
    let rewards: Vec<f32> = (0..steps)
        .map(|i| if i % 97 == 96 { 0.8 } else { 0.0 })
        .collect();
    let terminated: Vec<bool> = (0..steps).map(|i| i % 97 == 96).collect();
    Rollout {
        num_steps: steps,
        num_envs: 1,
        obs_len: 147,
        obs,
        actions,
        log_probs: vec![-(7f32).ln(); steps],
        values: (0..steps).map(|_| rng.random_range(-0.1f32..0.1)).collect(),
        rewards,
        terminated,
        truncated: vec![false; steps],
        truncation_values: vec![0.0; steps],
        last_values: vec![0.0],
    }
}

pub fn bench(args: LearnerBenchArgs) -> anyhow::Result<()> {
    if args.impala_iters > 0 && args.impala_batch == 0 {
        return Err(bad_input("--impala-batch must be at least 1"));
    }
    let device = headstart_policy::device_from_name(&args.device)?;
    let mut rng = seeded_rng(0, 77);
    let config = LearnerConfig {
        spec: ModelSpec::minigrid(),
        ppo: PpoConfig::minigrid(),
        bc: BcConfig::default(),
        seed: 0,
        backend: if args.candle_path {
            Backend::Candle
        } else {
            Backend::Auto
        },
    };
    let mut learner = Learner::new(config, &device)?;

    let rollout = synthetic_rollout(&mut rng, 2048);
    let ppo = time("PPO update", 2, args.ppo_iters, || {
        learner.ppo_update(&rollout)?;
        Ok(())
    })?;

    let rows = 10_000;
    let obs: Vec<u8> = (0..rows * 147).map(|_| rng.random_range(0..11u8)).collect();
    let actions: Vec<u8> = (0..rows).map(|_| rng.random_range(0..7u8)).collect();
    let mut demos = DemoRows::new(147, obs, actions)?;
    let bc = time("BC step", 20, args.bc_iters, || {
        learner.bc_step(&mut demos)?;
        Ok(())
    })?;

    // The host path's thread count follows RAYON_NUM_THREADS as candle's does (1: its two
    // shards run in turn on the calling thread).
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(2)
        .clamp(1, 2);
    let mut impala = serde_json::Value::Null;
    let mut impala_host = serde_json::Value::Null;
    let mut impala_gflop = serde_json::Value::Null;
    let mut gemm_peak = serde_json::Value::Null;
    if args.impala_iters > 0 {
        let spec = ModelSpec::procgen();
        let params = Params::init(&spec, &mut seeded_rng(0, 1), &device)?;
        let net = Network::new(&spec, &params.tensor_map(), &device)?;
        let obs: Vec<u8> = (0..args.impala_batch * spec.obs_len())
            .map(|_| rng.random_range(0..=255u8))
            .collect();
        let x = net.obs_tensor(&obs)?;
        let times = time("IMPALA forward+backward", 1, args.impala_iters, || {
            let out = net.forward(&x)?;
            let loss = (out.logits.sum_all()? + out.values.sum_all()?)?;
            let grads = loss.backward()?;
            device.synchronize()?; // CUDA kernels run asynchronously
            grads
                .get(params.entries()[0].1.as_tensor())
                .context("no gradient")?;
            Ok(())
        })?;
        impala = summary(times);

        // The same loss on the host path: dL/dlogits = dL/dvalues = 1.
        let host = HostImpala::from_tensors(&spec, &params.tensor_map())?;
        let mut work = ImpalaWork::new(threads == 2);
        let mut grads = host.zero_grads();
        let d_logits = vec![1f32; args.impala_batch * spec.num_actions()];
        let d_values = vec![1f32; args.impala_batch];
        let times = time(
            "IMPALA host forward+backward",
            1,
            args.impala_iters.max(5),
            || {
                host.forward(&obs, &mut work)?;
                host.backward(&mut work, &d_logits, &d_values, &mut grads);
                Ok(())
            },
        )?;
        let flops = host.fwd_bwd_flops(args.impala_batch);
        let mut host_summary = summary(times);
        let median_s = host_summary["median_ms"].as_f64().unwrap_or(f64::NAN) / 1e3;
        host_summary["gflop_per_s"] = serde_json::json!(flops / median_s / 1e9);
        host_summary["threads"] = serde_json::json!(threads);
        impala_host = host_summary;
        impala_gflop = serde_json::json!(flops / 1e9);
        gemm_peak = serde_json::json!(headstart_policy::dense::square_sgemm_gflops(1024, threads));
    }

    let out = serde_json::json!({
        "bench": "learner",
        "framework": "candle",
        "device": headstart_policy::device_name(&device),
        // MiniGrid PPO and BC: the fused CPU path (learner/src/fused) or candle's graph.
        "minigrid_path": learner.backend().as_str(),
        "rayon_threads": std::env::var("RAYON_NUM_THREADS").ok(),
        "ppo_update_2048x4x4": summary(ppo),
        "bc_step_256": summary(bc),
        // candle's graph, then the host path (its GFLOP/s from the FLOPs of one pass).
        "impala_fwd_bwd": impala,
        "impala_host_fwd_bwd": impala_host,
        "impala_fwd_bwd_gflop": impala_gflop,
        // One 1024^3 product through `gemm` on each of `threads` threads at once, summed.
        "gemm_peak_gflop_per_s": gemm_peak,
        "impala_batch": args.impala_batch,
    });
    println!("{out}");
    Ok(())
}
