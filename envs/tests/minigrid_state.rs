//! Single-env API: export/load of a full level, bad input, the action orders and the
//! `max_steps` override.

use headstart_envs::EnvError;
use headstart_envs::minigrid::{Action, ActionOrder, Cell, MiniGridEnv, RngKind, Task};

fn env(task: &str) -> MiniGridEnv {
    let mut env = MiniGridEnv::new(
        Task::from_id(task).unwrap(),
        RngKind::Numpy,
        ActionOrder::Upstream,
    );
    env.reset(11).unwrap();
    env
}

#[test]
fn loaded_state_steps_like_the_original() {
    let mut original = env("O2Dlh");
    for action in [2, 0, 2, 5, 2, 3] {
        original.step(action).unwrap();
    }
    let state = original.export_state();
    let json = serde_json::to_string(&state).unwrap();
    let mut copy = env("O2Dlh");
    copy.reset(99).unwrap();
    copy.load_state(&serde_json::from_str(&json).unwrap())
        .unwrap();
    assert_eq!(copy.export_state(), state);
    for action in [2, 2, 1, 2, 5, 2, 3, 0, 4, 2] {
        assert_eq!(copy.step(action).unwrap(), original.step(action).unwrap());
        assert_eq!(copy.image(), original.image());
    }
}

#[test]
fn invalid_states_are_rejected_and_change_nothing() {
    let mut env = env("O1Dlhb");
    let before = env.export_state();
    let mut on_wall = before.clone();
    on_wall.agent_pos = (0, 0);
    assert!(
        matches!(env.load_state(&on_wall), Err(EnvError::InvalidState(m)) if m.contains("Wall"))
    );
    let mut outside = before.clone();
    outside.agent_pos = (11, 2);
    assert!(
        matches!(env.load_state(&outside), Err(EnvError::InvalidState(m)) if m.contains("outside"))
    );
    let mut carrying_wall = before.clone();
    carrying_wall.carrying = Cell::Wall;
    assert!(env.load_state(&carrying_wall).is_err());
    let mut other_task = before.clone();
    other_task.task = "MiniGrid-Empty-5x5-v0".into();
    assert!(env.load_state(&other_task).is_err());
    assert_eq!(env.export_state(), before);
}

#[test]
fn out_of_range_actions_and_unseeded_first_reset_are_errors() {
    let mut fresh = MiniGridEnv::new(
        Task::from_id("MN7S8").unwrap(),
        RngKind::Gym021,
        ActionOrder::Paper,
    );
    assert!(matches!(
        fresh.reset_unseeded(),
        Err(EnvError::InvalidOption { .. })
    ));
    let mut env = env("MN7S8");
    assert!(matches!(
        env.step(7),
        Err(EnvError::ActionOutOfRange { action: 7, .. })
    ));
    assert!(matches!(
        env.step(255),
        Err(EnvError::ActionOutOfRange { .. })
    ));
    assert_eq!(env.step_count(), 0, "a rejected action takes no step");
}

#[test]
fn paper_order_is_a_relabelling_of_upstream() {
    let task = Task::from_id("O1Dlhb").unwrap();
    let mut upstream = MiniGridEnv::new(task, RngKind::Gym021, ActionOrder::Upstream);
    let mut paper = MiniGridEnv::new(task, RngKind::Gym021, ActionOrder::Paper);
    upstream.reset(5).unwrap();
    paper.reset(5).unwrap();
    for step in 0..200u32 {
        let action = [
            Action::Forward,
            Action::Toggle,
            Action::Pickup,
            Action::Left,
            Action::Drop,
        ][step as usize % 5];
        let a = upstream.step(ActionOrder::Upstream.encode(action)).unwrap();
        let b = paper.step(ActionOrder::Paper.encode(action)).unwrap();
        assert_eq!(a, b);
        assert_eq!(upstream.image(), paper.image());
    }
}

#[test]
fn max_steps_override_truncates_there_and_scales_the_reward() {
    let task = Task::from_id("MN12S10")
        .unwrap()
        .with_max_steps(480)
        .unwrap();
    let mut env = MiniGridEnv::new(task, RngKind::Numpy, ActionOrder::Upstream);
    env.reset(1).unwrap();
    for step in 1..=480 {
        let outcome = env.step(6).unwrap();
        assert_eq!(outcome.truncated, step == 480, "step {step}");
    }
    // Empty-5x5: the goal is 3 right and 3 down of (1,1): 6 forward moves and one turn.
    let mut empty = MiniGridEnv::new(
        Task::from_id("Empty-5x5")
            .unwrap()
            .with_max_steps(50)
            .unwrap(),
        RngKind::Numpy,
        ActionOrder::Upstream,
    );
    empty.reset(0).unwrap();
    let mut last = None;
    for action in [2, 2, 1, 2, 2] {
        last = Some(empty.step(action).unwrap());
    }
    let outcome = last.unwrap();
    assert!(outcome.terminated && !outcome.truncated);
    assert_eq!(outcome.reward, 1.0 - 0.9 * (5.0 / 50.0));
}
