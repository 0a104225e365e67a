//! The per-slot action generators live in `headstart_policy::slot_rng` (one copy, shared
//! with the serial learner so `train --serial` samples the same actions as the actors).

pub use headstart_policy::slot_rng::{eval_slot_rng, slot_rng};
