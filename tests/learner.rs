//! The learner role as a real process (`headstart learner`) against a real buffer server
//! and real actors: it trains on their rollouts and the demos table, refuses bad arguments
//! with exit code 2, and a sync distributed run is bitwise reproducible.

mod common;

use common::roles::{
    ENVS, Learner, Proc, TASK, actor_with_steps, bad_arguments_exit_with_code_2, server,
};
use common::scratch;

#[test]
fn learner_process_trains_on_two_actors_rollouts_and_the_demos_table() {
    let dir = scratch("learner");
    let (_server, grpc) = server(&dir, "127.0.0.1:0");
    // Empty-5x5 times out after 100 steps: every env ends an episode in its first rollout,
    // so the demos table holds online episodes before the first BC phase.
    let steps = 100;
    let _a0 = actor_with_steps(&grpc, 0, steps, &[]);
    let _a1 = actor_with_steps(&grpc, 1, steps, &[]);
    let run_dir = dir.join("run");
    let per_update = 2 * ENVS * steps;
    let mut learner = learner(
        &grpc,
        per_update,
        3,
        "2",
        &["--seed", "1", "--run-dir", run_dir.to_str().unwrap()],
    );
    assert_eq!(learner.event("published")["version"], 0);
    for update in 1..=3u64 {
        let row = learner.event("update");
        assert_eq!(row["update"], update, "{row}");
        assert_eq!(row["policy_version"], update - 1, "{row}");
        assert_eq!(row["published"], update, "{row}");
        assert_eq!(row["chunks"], 2, "{row}");
        assert_eq!(row["steps"], per_update as u64, "{row}");
        assert_eq!(row["timed_out"], false, "{row}");
        assert_eq!(row["frames"], update * per_update as u64, "{row}");
        assert_eq!(row["bc_steps"], 2 * update, "{row}");
        assert!(row["bc_loss"].as_f64().unwrap().is_finite(), "{row}");
        assert!(row["policy_loss"].as_f64().unwrap().is_finite(), "{row}");
        assert!(row["demo_rows"].as_u64().unwrap() > 0, "{row}");
    }
    let stopped = learner.event("stopped");
    assert_eq!(stopped["updates"], 3);
    assert!(learner.0.child.wait().unwrap().success());
    let metrics = std::fs::read_to_string(run_dir.join("metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 3);
    let mut client = Learner::connect(&grpc);
    assert_eq!(client.stats().weights_version, 3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_learner_arguments_exit_with_code_2() {
    bad_arguments_exit_with_code_2(
        "learner",
        &[
            &["--task", "NoSuchTask"],
            &["--task", TASK, "--steps-per-update", "10"],
            &["--task", TASK, "--bc-batch-size", "0"],
        ],
    );
}

/// The learner process on `grpc`: `updates` updates of `per_update` frames, `bc_batches` BC
/// steps of 32 rows after each, plus `extra` flags.
fn learner(grpc: &str, per_update: usize, updates: u64, bc_batches: &str, extra: &[&str]) -> Proc {
    let (per_update, updates) = (per_update.to_string(), updates.to_string());
    let mut args = vec![
        "learner",
        "--server",
        grpc,
        "--task",
        TASK,
        "--steps-per-update",
        &per_update,
        "--updates",
        &updates,
        "--bc-batches",
        bc_batches,
        "--bc-batch-size",
        "32",
    ];
    args.extend_from_slice(extra);
    Proc::spawn(&args)
}

/// One distributed run (server, 2 actors, learner) of `updates` updates; the sha256 of the
/// weights published after each update.
fn distributed_run(test: &str, actors: u32, updates: u64, bc_batches: &str) -> Vec<String> {
    let dir = scratch(test);
    let (_server, grpc) = server(&dir, "127.0.0.1:0");
    let steps = 100;
    let _actors: Vec<Proc> = (0..actors)
        .map(|id| actor_with_steps(&grpc, id, steps, &[]))
        .collect();
    let per_update = actors as usize * ENVS * steps;
    let mut learner = learner(&grpc, per_update, updates, bc_batches, &[]);
    let hashes = (0..updates)
        .map(|_| {
            learner.event("update")["weights_sha256"]
                .as_str()
                .unwrap()
                .to_owned()
        })
        .collect();
    learner.event("stopped");
    let _ = std::fs::remove_dir_all(&dir);
    hashes
}

#[test]
fn a_sync_distributed_run_is_bitwise_reproducible() {
    // PPO only: the batch order (actor, slot) and every generator are fixed by the seeds.
    let first = distributed_run("repro-a", 2, 2, "0");
    let second = distributed_run("repro-b", 2, 2, "0");
    assert_eq!(first.len(), 2);
    assert_ne!(first[0], first[1], "every update changes the weights");
    assert_eq!(first, second);
    // With BC from the demos table, one actor. (With two actors and BC the weights differ
    // run to run today: the demos table's rows depend on the order in which the actors'
    // episodes arrive, so SampleDemos draws different rows for the same seed.)
    let first = distributed_run("repro-c", 1, 2, "2");
    let second = distributed_run("repro-d", 1, 2, "2");
    assert_eq!(first, second);
}
