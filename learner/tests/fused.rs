//! The learner's fused CPU path (MiniGrid MLPs) against candle's graph over whole updates:
//! the same rollout and demos move the parameters the same way, and the logged terms agree.

mod common;

use candle_core::Device;
use headstart_learner::{Backend, BcConfig, DemoRows, Learner, LearnerConfig, PpoConfig};
use headstart_policy::ModelSpec;

fn learner(candle: bool) -> Learner {
    let config = LearnerConfig {
        spec: ModelSpec::minigrid(),
        ppo: PpoConfig::minigrid(),
        bc: BcConfig {
            batch_size: 64,
            pretrain_steps: 0,
            bc_batches: 5,
        },
        seed: 21,
        backend: if candle {
            Backend::Candle
        } else {
            Backend::Fused
        },
    };
    let l = Learner::new(config, &Device::Cpu).unwrap();
    assert_eq!(
        l.backend(),
        if candle {
            Backend::Candle
        } else {
            Backend::Fused
        }
    );
    l
}

fn flat_params(l: &Learner) -> Vec<(String, Vec<f32>)> {
    l.params()
        .entries()
        .iter()
        .map(|(p, v)| {
            let values = v.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            (p.name.clone(), values)
        })
        .collect()
}

/// Parameter changes agree: `|d_fused - d_candle| <= 2% of the largest change` of each
/// tensor (Adam turns float-rounding differences of near-zero gradients into differences of
/// a fraction of lr; a wrong gradient term moves whole tensors the wrong way).
fn assert_same_moves(before: &[(String, Vec<f32>)], fused: &Learner, candle: &Learner) {
    for (((name, p0), (_, pf)), (_, pc)) in before
        .iter()
        .zip(flat_params(fused))
        .zip(flat_params(candle))
    {
        let moves_c: Vec<f32> = pc.iter().zip(p0).map(|(a, b)| a - b).collect();
        let scale = moves_c.iter().fold(0f32, |m, d| m.max(d.abs()));
        assert!(scale > 0.0, "{name} did not move");
        let mut far = 0;
        for ((a, b), d) in pf.iter().zip(p0).zip(&moves_c) {
            if ((a - b) - d).abs() > 0.02 * scale {
                far += 1;
            }
        }
        // Allow a handful of near-zero-gradient elements to differ more.
        assert!(
            far * 200 <= p0.len(),
            "{name}: {far} of {} elements moved differently",
            p0.len()
        );
    }
}

#[test]
fn a_ppo_update_and_bc_steps_move_the_parameters_as_candle_does() {
    let mut fused = learner(false);
    let mut candle = learner(true);
    let before = flat_params(&fused);
    assert_eq!(before, flat_params(&candle), "same seed, same init");

    let mut env = common::minigrid_env("MiniGrid-ObstructedMaze-1Dlhb-v0", 8, 4);
    let mut rng = headstart_learner::seeded_rng(4, 3);
    let rollout = common::rollout_with_one_rng(
        &mut env,
        fused.network(),
        128,
        true,
        &mut rng,
        &mut Vec::new(),
    )
    .unwrap();
    let sf = fused.ppo_update(&rollout).unwrap();
    let sc = candle.ppo_update(&rollout).unwrap();
    for (name, a, b) in [
        ("policy_loss", sf.policy_loss, sc.policy_loss),
        ("value_loss", sf.value_loss, sc.value_loss),
        ("entropy", sf.entropy, sc.entropy),
        ("grad_norm actor", sf.grad_norms[0], sc.grad_norms[0]),
        ("grad_norm critic", sf.grad_norms[1], sc.grad_norms[1]),
    ] {
        assert!(
            (a - b).abs() <= 1e-3 * b.abs().max(1e-3),
            "{name}: fused {a}, candle {b}"
        );
    }
    assert_eq!(fused.counters(), candle.counters());
    assert_same_moves(&before, &fused, &candle);

    // BC from the rollout's own (observation, action) rows.
    let mut demos = DemoRows::new(
        rollout.obs_len,
        rollout.obs.clone(),
        rollout.actions.clone(),
    )
    .unwrap();
    let before = flat_params(&fused);
    let lf = fused.bc_steps(&mut demos, 5).unwrap();
    let lc = candle.bc_steps(&mut demos, 5).unwrap();
    assert!(
        (lf - lc).abs() <= 1e-3 * lc.abs(),
        "bc loss: fused {lf}, candle {lc}"
    );
    assert_eq!(fused.counters(), candle.counters());
    let after: Vec<_> = flat_params(&fused);
    for ((name, a), (_, b)) in after.iter().zip(&before) {
        if name.starts_with("critic.") {
            assert_eq!(a, b, "BC leaves the critic alone");
        }
    }
}
