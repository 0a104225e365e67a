//! Times the host IMPALA forward+backward alone (no candle), for profiling:
//! `cargo run --release -p headstart-policy --example host_impala_timing -- [batch] [iters] [threads]`.

use std::time::Instant;

use candle_core::Device;
use headstart_policy::host_impala::{HostImpala, ImpalaWork};
use headstart_policy::{ModelSpec, Params};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

fn main() {
    let arg = |i: usize, default: usize| {
        std::env::args()
            .nth(i)
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let (batch, iters, threads) = (arg(1, 256), arg(2, 5), arg(3, 2));
    let spec = ModelSpec::procgen();
    let mut rng = Pcg64::seed_from_u64(0);
    let params = Params::init(&spec, &mut rng, &Device::Cpu).expect("params");
    let host = HostImpala::from_tensors(&spec, &params.tensor_map()).expect("host net");
    let obs: Vec<u8> = (0..batch * spec.obs_len()).map(|_| rng.random()).collect();
    let mut work = ImpalaWork::new(threads == 2);
    let mut grads = host.zero_grads();
    let d_logits = vec![1f32; batch * spec.num_actions()];
    let d_values = vec![1f32; batch];
    for i in 0..=iters {
        let t = Instant::now();
        host.forward(&obs, &mut work).expect("forward");
        let fwd = t.elapsed().as_secs_f64();
        host.backward(&mut work, &d_logits, &d_values, &mut grads);
        let all = t.elapsed().as_secs_f64();
        if i > 0 {
            println!(
                "forward {:.1} ms, backward {:.1} ms, {:.1} GFLOP/s",
                fwd * 1e3,
                (all - fwd) * 1e3,
                host.fwd_bwd_flops(batch) / all / 1e9
            );
        }
    }
}
