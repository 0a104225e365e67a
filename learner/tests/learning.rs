//! The learning test: PPO alone (lr 3e-4, the paper's other MiniGrid values) reaches
//! return_mean100 >= 0.9 on DoorKey-5x5 within 500k frames, serial mode, 16 envs x 128 steps.

mod common;

use candle_core::Device;
use headstart_learner::BcConfig;
use headstart_learner::serial::SerialRun;

#[test]
fn ppo_learns_doorkey_5x5_within_500k_frames() {
    let bc = BcConfig {
        bc_batches: 0,
        ..BcConfig::default()
    };
    let config = common::serial_config(1, 3e-4, 2048, 500_000, bc);
    let env = common::minigrid_env("DoorKey-5x5", 16, 1);
    let mut run = SerialRun::new(config, env, &Device::Cpu).unwrap();
    run.pretrain(None).unwrap();
    let mut best = f64::NEG_INFINITY;
    while !run.done() {
        let row = run.update(None).unwrap();
        let r = row.return_mean100.unwrap_or(0.0);
        best = best.max(r);
        if row.update.is_multiple_of(10) {
            eprintln!(
                "frames {} return_mean100 {r:.3} entropy {:.3} wall {:.1}s",
                row.frames, row.entropy, row.wall_s
            );
        }
        if r >= 0.9 {
            eprintln!(
                "reached {r:.3} at {} frames after {:.1}s",
                row.frames, row.wall_s
            );
            return;
        }
    }
    panic!("return_mean100 peaked at {best:.3}, never 0.9 within 500k frames");
}

#[test]
fn ppo_learns_doorkey_5x5_with_the_papers_single_env_2048_steps() {
    let bc = BcConfig {
        bc_batches: 0,
        ..BcConfig::default()
    };
    let config = common::serial_config(2, 3e-4, 2048, 500_000, bc);
    let env = common::minigrid_env("DoorKey-5x5", 1, 2);
    let mut run = SerialRun::new(config, env, &Device::Cpu).unwrap();
    let mut best = f64::NEG_INFINITY;
    while !run.done() {
        let row = run.update(None).unwrap();
        let r = row.return_mean100.unwrap_or(0.0);
        best = best.max(r);
        if r >= 0.9 {
            eprintln!(
                "1 env: reached {r:.3} at {} frames after {:.1}s",
                row.frames, row.wall_s
            );
            return;
        }
    }
    panic!("1 env: return_mean100 peaked at {best:.3}, never 0.9 within 500k frames");
}
