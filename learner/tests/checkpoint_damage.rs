//! Damaged checkpoints (truncated at many lengths, bit flips, random bytes, a 2^60 length
//! field) are refused with an error, never a panic or a huge allocation. The same file
//! seeds the `checkpoint` fuzz target (`fuzz/`, docs/BENCHMARKS.md).

#[path = "../../tests/support/mutate.rs"]
mod mutate;

use std::path::Path;

use candle_core::Device;
use headstart_learner::{BcConfig, Learner, LearnerConfig, PpoConfig};
use headstart_policy::ModelSpec;

#[global_allocator]
static ALLOC: mutate::CappedAlloc = mutate::CappedAlloc;

/// The checkpoint of a freshly initialised learner with a tiny MLP (a few KB).
fn checkpoint() -> Vec<u8> {
    let config = LearnerConfig {
        spec: ModelSpec::MinigridMlp {
            obs_len: 3,
            hidden: 2,
            num_actions: 2,
        },
        ppo: PpoConfig::minigrid(),
        bc: BcConfig::default(),
        seed: 1,
        backend: Default::default(),
    };
    Learner::new(config, &Device::Cpu)
        .unwrap()
        .checkpoint_bytes(&serde_json::Value::Null)
        .unwrap()
}

#[test]
fn damaged_checkpoints_are_refused() {
    let valid = checkpoint();
    Learner::from_checkpoint_bytes(&valid, &Device::Cpu).unwrap();
    let mut refused = 0;
    for bytes in mutate::mutants(&valid, 6, 2000) {
        if let Err(error) = Learner::from_checkpoint_bytes(&bytes, &Device::Cpu) {
            assert!(!error.to_string().is_empty());
            refused += 1;
        }
    }
    assert!(refused > 500, "only {refused} refused");
}

/// Writes the fuzz target's seed (`fuzz/corpus/checkpoint/seed-*`).
#[test]
#[ignore = "run by hand to refresh the fuzz seeds"]
fn write_fuzz_seeds() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/checkpoint");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("seed-valid"), checkpoint()).unwrap();
}
