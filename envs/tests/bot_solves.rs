//! The expert bot wins every level it is given on each task, with episodes that are
//! internally consistent (reward only at the end, ending by termination). The 1,000-level
//! success/length measurement runs through `headstart demos generate` (docs/BENCHMARKS.md).

use headstart_envs::bot::{DemoPolicy, run_episode};
use headstart_envs::minigrid::{ActionOrder, MiniGridEnv, RngKind, Task};
use rand::SeedableRng;
use rand_pcg::Pcg64;

fn solve_levels(
    task_id: &str,
    rng_kind: RngKind,
    order: ActionOrder,
    seeds: std::ops::Range<u64>,
) -> Vec<usize> {
    let task = Task::from_id(task_id).unwrap();
    let mut env = MiniGridEnv::new(task, rng_kind, order);
    let mut rng = Pcg64::seed_from_u64(0);
    let mut lengths = Vec::new();
    for seed in seeds {
        let mut policy = DemoPolicy::Expert {
            epsilon: 0.0,
            rng: &mut rng,
            max_states: headstart_envs::bot::DEFAULT_MAX_STATES,
        };
        let episode = run_episode(&mut env, seed, &mut policy)
            .unwrap_or_else(|e| panic!("{task_id} seed {seed}: {e}"));
        assert!(
            episode.success && episode.terminated,
            "{task_id} seed {seed}: bot did not win"
        );
        assert_eq!(episode.random_actions, 0);
        let len = episode.actions.len();
        assert_eq!(episode.obs.len(), len * 147);
        assert!(episode.rewards[..len - 1].iter().all(|&r| r == 0.0));
        let expected = 1.0 - 0.9 * (len as f64 / f64::from(task.max_steps));
        assert_eq!(
            episode.rewards[len - 1],
            expected as f32,
            "{task_id} seed {seed}"
        );
        lengths.push(len);
    }
    lengths
}

#[test]
fn bot_solves_obstructed_maze_1dlhb() {
    let lengths = solve_levels("O1Dlhb", RngKind::Numpy, ActionOrder::Upstream, 0..20);
    eprintln!("O1Dlhb lengths {lengths:?}");
}

#[test]
fn bot_solves_obstructed_maze_1dlhb_paper_levels_and_order() {
    solve_levels("O1Dlhb", RngKind::Gym021, ActionOrder::Paper, 0..10);
}

#[test]
fn bot_solves_obstructed_maze_2dlh() {
    let lengths = solve_levels("O2Dlh", RngKind::Numpy, ActionOrder::Upstream, 0..10);
    eprintln!("O2Dlh lengths {lengths:?}");
}

#[test]
fn bot_solves_multiroom() {
    let lengths = solve_levels("MN7S8", RngKind::Numpy, ActionOrder::Upstream, 0..10);
    eprintln!("MN7S8 lengths {lengths:?}");
    let lengths = solve_levels("MN12S10", RngKind::Numpy, ActionOrder::Upstream, 0..5);
    eprintln!("MN12S10 lengths {lengths:?}");
}

#[test]
fn bot_solves_small_test_envs() {
    for task in [
        "Empty-5x5",
        "Empty-8x8",
        "DoorKey-5x5",
        "DoorKey-8x8",
        "KeyCorridorS3R1",
        "MultiRoom-N2-S4",
        "ObstructedMaze-1Dl",
        "ObstructedMaze-1Dlh",
    ] {
        solve_levels(task, RngKind::Numpy, ActionOrder::Upstream, 0..10);
    }
}

#[test]
fn bot_plans_are_shortest_on_levels_with_a_known_optimum() {
    // Empty-NxN: agent at (1,1) facing east, goal at (N-2,N-2): (N-3) forwards, one right
    // turn, (N-3) forwards.
    assert_eq!(
        solve_levels("Empty-5x5", RngKind::Numpy, ActionOrder::Upstream, 0..1),
        vec![5]
    );
    assert_eq!(
        solve_levels("Empty-8x8", RngKind::Numpy, ActionOrder::Upstream, 0..1),
        vec![11]
    );
}

/// Shortest winning episode length by brute force: breadth-first over clones of the real
/// env with all 7 actions and no pruning (feasible only on small levels).
fn brute_force_optimum(env: &MiniGridEnv) -> Option<usize> {
    use std::collections::{HashSet, VecDeque};
    type Key = (
        Vec<headstart_envs::minigrid::Cell>,
        (usize, usize),
        u8,
        headstart_envs::minigrid::Cell,
    );
    let key = |e: &MiniGridEnv| -> Key {
        (
            e.grid().cells().to_vec(),
            e.agent_pos(),
            e.agent_dir(),
            e.carrying(),
        )
    };
    let mut seen: HashSet<Key> = HashSet::from([key(env)]);
    let mut frontier = VecDeque::from([(env.clone(), 0usize)]);
    while let Some((state, depth)) = frontier.pop_front() {
        for action in 0..7u8 {
            let mut next = state.clone();
            let outcome = next.step(action).unwrap();
            if outcome.reward > 0.0 {
                return Some(depth + 1);
            }
            if !(outcome.terminated || outcome.truncated) && seen.insert(key(&next)) {
                frontier.push_back((next, depth + 1));
            }
        }
    }
    None
}

#[test]
fn bot_pruning_keeps_plans_optimal() {
    for (task_id, seeds) in [
        ("DoorKey-5x5", 0..6u64),
        ("ObstructedMaze-1Dl", 0..3),
        ("KeyCorridorS3R1", 0..3),
        ("O1Dlhb", 0..5),
        ("O2Dlh", 0..3),
        ("MN7S8", 0..2),
    ] {
        let task = Task::from_id(task_id).unwrap();
        let lengths = solve_levels(
            task_id,
            RngKind::Numpy,
            ActionOrder::Upstream,
            seeds.clone(),
        );
        for (seed, bot_length) in seeds.zip(lengths) {
            let mut env = MiniGridEnv::new(task, RngKind::Numpy, ActionOrder::Upstream);
            env.reset(seed).unwrap();
            assert_eq!(
                Some(bot_length),
                brute_force_optimum(&env),
                "{task_id} seed {seed}"
            );
        }
    }
}
