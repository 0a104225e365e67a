//! Serial mode: same seed gives the same bits; a resumed run continues bit-identically.

mod common;

use candle_core::Device;
use headstart_envs::minigrid::MiniGridVecEnv;
use headstart_learner::metrics::{PhaseMs, UpdateRow};
use headstart_learner::serial::SerialRun;
use headstart_learner::{BcConfig, DemoRows};

/// A small fixed demo table (rows of constant-ish obs, action = a function of the obs).
fn demos() -> DemoRows {
    let rows = 64;
    let obs: Vec<u8> = (0..rows * 147)
        .map(|i| ((i * 7 + i / 147) % 11) as u8)
        .collect();
    let actions: Vec<u8> = (0..rows).map(|r| (r % 3) as u8).collect();
    DemoRows::new(147, obs, actions).unwrap()
}

fn config() -> headstart_learner::serial::SerialConfig {
    let bc = BcConfig {
        batch_size: 32,
        pretrain_steps: 3,
        bc_batches: 2,
    };
    common::serial_config(7, 3e-4, 256, 1_000_000, bc)
}

fn env() -> MiniGridVecEnv {
    common::minigrid_env("DoorKey-5x5", 4, 7)
}

/// The row without its timing fields (fps, wall_s, phase_ms), which are not reproducible.
fn timeless(row: &UpdateRow) -> UpdateRow {
    UpdateRow {
        fps: 0.0,
        wall_s: 0.0,
        phase_ms: PhaseMs {
            rollout_wait: 0.0,
            ppo: 0.0,
            bc: 0.0,
        },
        ..row.clone()
    }
}

fn run_updates(
    run: &mut SerialRun<MiniGridVecEnv>,
    demos: &mut DemoRows,
    n: usize,
) -> Vec<UpdateRow> {
    (0..n)
        .map(|_| timeless(&run.update(Some(demos)).unwrap()))
        .collect()
}

#[test]
fn same_seed_same_bits() {
    let mut outs = Vec::new();
    for _ in 0..2 {
        let mut d = demos();
        let mut run = SerialRun::new(config(), env(), &Device::Cpu).unwrap();
        run.pretrain(Some(&mut d)).unwrap();
        let rows = run_updates(&mut run, &mut d, 3);
        outs.push((
            rows,
            run.learner()
                .checkpoint_bytes(&serde_json::Value::Null)
                .unwrap(),
        ));
    }
    assert_eq!(outs[0].0, outs[1].0, "metrics rows differ");
    assert!(
        outs[0].1 == outs[1].1,
        "learner state (weights, Adam moments, RNG) differs"
    );
    // Not vacuous: the run did train.
    assert!(
        outs[0]
            .0
            .iter()
            .all(|r| r.bc_loss.is_some() && r.policy_loss.is_finite())
    );
    assert_eq!(outs[0].0[2].frames, 3 * 256);

    // A different seed gives a different run.
    let mut d = demos();
    let mut cfg = config();
    cfg.learner.seed = 8;
    let mut run = SerialRun::new(cfg, env(), &Device::Cpu).unwrap();
    run.pretrain(Some(&mut d)).unwrap();
    assert_ne!(run_updates(&mut run, &mut d, 1)[0], outs[0].0[0]);
}

#[test]
fn resume_continues_bit_identically() {
    // Uninterrupted: pretrain + 4 updates.
    let mut d = demos();
    let mut straight = SerialRun::new(config(), env(), &Device::Cpu).unwrap();
    straight.pretrain(Some(&mut d)).unwrap();
    let rows = run_updates(&mut straight, &mut d, 4);

    // Interrupted after 2 updates: checkpoint bytes, a fresh env, resume, 2 more.
    let mut d2 = demos();
    let mut first = SerialRun::new(config(), env(), &Device::Cpu).unwrap();
    first.pretrain(Some(&mut d2)).unwrap();
    let head = run_updates(&mut first, &mut d2, 2);
    let bytes = first.checkpoint_bytes().unwrap();
    drop(first);
    let mut resumed = SerialRun::resume(&bytes, env(), &Device::Cpu, Some(&mut d2)).unwrap();
    // Pre-training is not repeated after a resume.
    resumed.pretrain(Some(&mut d2)).unwrap();
    let tail = run_updates(&mut resumed, &mut d2, 2);

    assert_eq!(head, rows[..2]);
    assert_eq!(
        tail,
        rows[2..],
        "resumed rows differ from the uninterrupted run"
    );
    let a = straight
        .learner()
        .checkpoint_bytes(&serde_json::Value::Null)
        .unwrap();
    let b = resumed
        .learner()
        .checkpoint_bytes(&serde_json::Value::Null)
        .unwrap();
    assert!(a == b, "final learner state differs after resume");
    assert_eq!(
        straight.learner().weights_bytes().unwrap(),
        resumed.learner().weights_bytes().unwrap()
    );
}

#[test]
fn resume_refuses_an_env_that_does_not_fit() {
    let mut run = SerialRun::new(config(), env(), &Device::Cpu).unwrap();
    run.update(None).unwrap();
    let bytes = run.checkpoint_bytes().unwrap();
    // 3 envs do not divide the 256 steps per update the run was configured with.
    let err = SerialRun::resume(
        &bytes,
        common::minigrid_env("DoorKey-5x5", 3, 7),
        &Device::Cpu,
        None,
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("steps_per_update"), "{err}");
    assert!(SerialRun::resume(b"garbage", env(), &Device::Cpu, None).is_err());
}
