//! One action-sampling generator per env slot, seeded from (run seed, global env slot), so a
//! synchronous run does not depend on how the envs are split across actor processes, and
//! the serial mode (`headstart train --serial`, one process) draws exactly the same actions
//! as the service. The only copy: actors and the serial learner both call these.

use rand_pcg::Pcg64;

/// Keeps action streams apart from the envs' level-sampler streams (which use the same run
/// seed and slot numbers with another constant).
const ACTION_DOMAIN: u128 = 0xac71_0a5a_u128 << 64;
/// Evaluators draw from their own streams, apart from the training actors'.
const EVAL_DOMAIN: u128 = 0xe7a1_0a5a_u128 << 64;

/// The action generator of global env slot `slot` in a run seeded with `seed`.
pub fn slot_rng(seed: u64, slot: u32) -> Pcg64 {
    Pcg64::new(ACTION_DOMAIN | u128::from(seed), u128::from(slot))
}

/// The action generator of an evaluator's env slot `slot`.
pub fn eval_slot_rng(seed: u64, slot: u32) -> Pcg64 {
    Pcg64::new(EVAL_DOMAIN | u128::from(seed), u128::from(slot))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_repeat_per_slot_and_differ_across_slots_seeds_and_roles() {
        let draw = |mut rng: Pcg64| (0..8).map(|_| rng.random::<u64>()).collect::<Vec<_>>();
        assert_eq!(draw(slot_rng(3, 5)), draw(slot_rng(3, 5)));
        assert_ne!(draw(slot_rng(3, 5)), draw(slot_rng(3, 6)));
        assert_ne!(draw(slot_rng(3, 5)), draw(slot_rng(4, 5)));
        assert_ne!(draw(slot_rng(3, 5)), draw(eval_slot_rng(3, 5)));
    }
}
