//! Unit tests of `headstart env`: replay lines against a Python fixture, and bad arguments.

use super::*;
use crate::cmd::is_bad_input;

/// Replays the first episode of a committed Python fixture through `write_replay`: the
/// printed images, reward bits and flags are Python's.
#[test]
fn replay_lines_reproduce_a_python_fixture() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/minigrid/ObstructedMaze-1Dlhb.gym021.jsonl"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let record: serde_json::Value = text
        .lines()
        .skip(1)
        .map(|line| serde_json::from_str::<serde_json::Value>(line).unwrap())
        .find(|r| r["episodes"][0]["final"]["terminated"] == true)
        .expect("a fixture episode that ends by success");
    let episode = &record["episodes"][0];
    let actions: Vec<u8> = episode["actions"]
        .as_str()
        .unwrap()
        .bytes()
        .map(|b| b - b'0')
        .collect();
    let task = parse_task("MiniGrid-ObstructedMaze-1Dlhb-v0", None).unwrap();
    let mut env = MiniGridEnv::new(task, RngKind::Gym021, ActionOrder::Paper);
    env.reset(record["seed"].as_u64().unwrap()).unwrap();
    let mut extra = actions.clone();
    extra.extend([2, 2, 2]); // past the end: must not be applied
    let mut out = Vec::new();
    write_replay(&mut env, &extra, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), actions.len() + 1);
    assert!(text.starts_with(r#"{"t":0,"image":""#));
    assert_eq!(lines[0]["image"], episode["image"]);
    for (i, image) in episode["full_images"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        assert_eq!(&lines[i + 1]["image"], image);
        assert_eq!(lines[i + 1]["action"], actions[i]);
    }
    let last = lines.last().unwrap();
    let reward = last["reward"].as_f64().unwrap();
    assert_eq!(
        hex::encode(reward.to_le_bytes()),
        episode["final"]["reward_bits"].as_str().unwrap()
    );
    assert_eq!(last["terminated"], true);
    assert_eq!(last["image"], episode["final"]["image"]);
}

#[test]
fn bad_arguments_are_bad_input() {
    assert!(is_bad_input(
        &parse_task("MiniGrid-Unknown-v0", None).unwrap_err()
    ));
    assert!(is_bad_input(&parse_task("O1Dlhb", Some(0)).unwrap_err()));
    assert!(is_bad_input(&parse_rng("pcg").unwrap_err()));
    assert!(is_bad_input(
        &parse_actions("2,7", ActionOrder::Upstream).unwrap_err()
    ));
    assert!(is_bad_input(
        &parse_actions("2,,1", ActionOrder::Paper).unwrap_err()
    ));
    assert_eq!(
        parse_actions("2, 0,6", ActionOrder::Upstream).unwrap(),
        [2, 0, 6]
    );
    let replay_args = |seed: &str| ReplayArgs {
        task: "O1Dlhb".into(),
        seed: seed.into(),
        rng: "numpy".into(),
        action_order: "upstream".into(),
        actions: "2".into(),
        max_steps: None,
    };
    for seed in ["-1", "18446744073709551616", "abc"] {
        assert!(
            is_bad_input(&replay(&replay_args(seed)).unwrap_err()),
            "seed {seed}"
        );
    }
}
