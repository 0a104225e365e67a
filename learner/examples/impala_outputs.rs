//! The Procgen IMPALA network's initial weights and outputs, for checking the network against
//! another implementation (`benches/impala_torch_check.py` loads both into PyTorch):
//! `cargo run --release -p headstart-learner --example impala_outputs -- OBS_FILE N OUT SEED`.
//!
//! Initialises the parameters as a learner with `learner.seed = SEED` does, writes them to
//! `OUT.weights.safetensors`, runs the actors' inference network on the `N` raw u8 frames
//! of `OBS_FILE` (`[N, 64, 64, 3]`, row-major) and writes `OUT.logits.f32` (`[N, 15]`) and
//! `OUT.values.f32` (`[N]`), little-endian.

use candle_core::Device;
use headstart_learner::{BcConfig, Learner, LearnerConfig, PpoConfig};
use headstart_policy::{ModelSpec, Network};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, obs_path, frames, out, seed] = args.as_slice() else {
        eprintln!("usage: impala_outputs OBS_FILE N OUT SEED");
        std::process::exit(2);
    };
    let frames: usize = frames.parse().expect("N: a number of frames");
    let seed: u64 = seed.parse().expect("SEED: an integer");
    let spec = ModelSpec::procgen();
    // The weights a learner with this seed starts from, initialised by the learner itself.
    let learner = Learner::new(
        LearnerConfig {
            spec: spec.clone(),
            ppo: PpoConfig::procgen(),
            bc: BcConfig {
                batch_size: 256,
                pretrain_steps: 0,
                bc_batches: 0,
            },
            seed,
            backend: Default::default(),
        },
        &Device::Cpu,
    )
    .expect("learner");
    let tensors = learner.params().tensor_map();
    candle_core::safetensors::save(&tensors, format!("{out}.weights.safetensors"))
        .expect("writing the weights");
    let obs = std::fs::read(obs_path).expect("reading OBS_FILE");
    assert_eq!(
        obs.len(),
        frames * spec.obs_len(),
        "OBS_FILE holds N frames"
    );
    let net = Network::for_inference(&spec, &tensors, &Device::Cpu).expect("network");
    let outputs = net
        .forward(&net.obs_tensor(&obs).expect("obs"))
        .expect("forward");
    let logits: Vec<f32> = outputs
        .logits
        .flatten_all()
        .and_then(|t| t.to_vec1())
        .unwrap();
    let values: Vec<f32> = outputs.values.to_vec1().unwrap();
    let le = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    std::fs::write(format!("{out}.logits.f32"), le(&logits)).expect("writing logits");
    std::fs::write(format!("{out}.values.f32"), le(&values)).expect("writing values");
}
