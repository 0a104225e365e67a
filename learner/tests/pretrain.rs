//! BC pre-training on expert-bot demonstrations gives ObstructedMaze-1Dlhb a clearly non-zero
//! return before any RL (the paper: about 0.4 after 3,000 steps on its 90% buffer).
//!
//! The demos are recorded here by the envs crate's expert bot (breadth-first planner, no
//! noise) on training levels 0..250, the same number of levels as the paper's 90% buffer.

mod common;

use candle_core::Device;
use headstart_envs::bot::{DEFAULT_MAX_STATES, DemoPolicy, run_episode};
use headstart_envs::minigrid::{ActionOrder, MiniGridEnv, RngKind, Task};
use headstart_learner::serial::SerialRun;
use headstart_learner::{BcConfig, DemoRows, seeded_rng};

fn bot_demos(levels: u64) -> DemoRows {
    let mut env = MiniGridEnv::new(
        Task::from_id("O1Dlhb").unwrap(),
        RngKind::Numpy,
        ActionOrder::Upstream,
    );
    let mut rng = seeded_rng(0, 42);
    let (mut obs, mut actions) = (Vec::new(), Vec::new());
    for level in 0..levels {
        let mut policy = DemoPolicy::Expert {
            epsilon: 0.0,
            rng: &mut rng,
            max_states: DEFAULT_MAX_STATES,
        };
        let ep = run_episode(&mut env, level, &mut policy).unwrap();
        assert!(ep.success, "the expert solves level {level}");
        obs.extend_from_slice(&ep.obs);
        actions.extend_from_slice(&ep.actions);
    }
    DemoRows::new(147, obs, actions).unwrap()
}

#[test]
fn bc_pretraining_gives_o1dlhb_a_clearly_nonzero_initial_return() {
    let t0 = std::time::Instant::now();
    let mut demos = bot_demos(250);
    eprintln!(
        "{} demo rows in {:.1}s",
        demos.actions().len(),
        t0.elapsed().as_secs_f64()
    );
    // Paper's pre-training: 3,000 BC steps of 256 rows at lr 1e-4, no concurrent BC here.
    let bc = BcConfig {
        batch_size: 256,
        pretrain_steps: 3_000,
        bc_batches: 0,
    };
    // 16 envs x 2048 steps: every env finishes at least 7 episodes (time limit 288), so the
    // 100-episode window is full and slow, failed episodes are counted too.
    let config = common::serial_config(0, 1e-4, 32_768, 32_768, bc);
    let mut run =
        SerialRun::new(config, common::minigrid_env("O1Dlhb", 16, 0), &Device::Cpu).unwrap();
    let loss = run.pretrain(Some(&mut demos)).unwrap().unwrap();
    eprintln!(
        "pre-training mean loss {loss:.3} after {:.1}s",
        t0.elapsed().as_secs_f64()
    );
    // The first rollout is played by the pre-trained policy before any PPO step changes it.
    let row = run.update(None).unwrap();
    let ret = row
        .return_mean100
        .expect("episodes finished in the first rollout");
    eprintln!(
        "frame-0 policy: return_mean100 {ret:.3}, success {:.2} over {} episodes ({:.1}s)",
        row.success_rate100.unwrap(),
        row.episodes_total,
        t0.elapsed().as_secs_f64()
    );
    assert!(ret > 0.2, "initial return {ret} is not clearly above zero");

    // Without pre-training the same run starts near zero.
    let config = common::serial_config(
        0,
        1e-4,
        32_768,
        32_768,
        BcConfig {
            bc_batches: 0,
            ..BcConfig::default()
        },
    );
    let mut scratch =
        SerialRun::new(config, common::minigrid_env("O1Dlhb", 16, 0), &Device::Cpu).unwrap();
    let base = scratch.update(None).unwrap().return_mean100.unwrap_or(0.0);
    eprintln!("untrained policy: return_mean100 {base:.3}");
    assert!(
        base < ret / 2.0,
        "pre-training should clearly beat a random start ({base} vs {ret})"
    );
}
