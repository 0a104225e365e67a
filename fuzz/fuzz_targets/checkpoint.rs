//! The checkpoint loader (`checkpoints/latest.safetensors`): the learner's own restore.
#![no_main]

use candle_core::Device;
use headstart_learner::Learner;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = Learner::from_checkpoint_bytes_with(data, &Device::Cpu);
});
