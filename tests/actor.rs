//! Actors as real processes against a real buffer server: `headstart buffer-server` plus
//! `headstart actor` processes, with this test acting as the learner over gRPC (publish
//! weights, take `NextRollout(v)`; the learner process itself: tests/learner.rs). Covers sync hand-over ordered by (actor, slot), chunks
//! bit-identical to the in-process rollout core, `kill -9` of an actor and its rejoin, an
//! actor started before its server, and an evaluator on test levels; and the same actor
//! over the server's shared-memory uplink (`--shm`), through a `kill -9` of the server.

mod common;

use headstart_actor::{ActorConfig, Slots, build_env, collect_rollout, slot_rng};
use headstart_envs::minigrid::SeedRange;
use prost::Message;

use common::roles::{
    ENVS, Learner, SEED, STEPS, TASK, actor, bad_arguments_exit_with_code_2, layout,
    listen_address, server, server_with,
};
use common::scratch;

/// What actor `actor_id` must send for its first rollouts, computed in-process.
fn expected_chunks(learner: &Learner, actor_id: u32, versions: &[u64]) -> Vec<Vec<u8>> {
    let mut config = ActorConfig::rollout("grpc://127.0.0.1:1", TASK, ENVS, actor_id, SEED);
    config.train_levels = SeedRange::new(0, 50).unwrap();
    let (mut env, info) = build_env(&config).unwrap();
    env.reset().unwrap();
    let mut slots = Slots::new(info, actor_id, config.first_slot().unwrap(), ENVS, |slot| {
        slot_rng(SEED, slot)
    });
    versions
        .iter()
        .map(|&v| {
            let policy = headstart_actor::Policy::from_safetensors(v, &learner.weights(v)).unwrap();
            collect_rollout(env.as_mut(), &policy, &mut slots, STEPS)
                .unwrap()
                .chunk
                .encode_to_vec()
        })
        .collect()
}

#[test]
fn two_actors_feed_sync_batches_survive_a_kill_and_rejoin() {
    let dir = scratch("sync");
    let (_server, grpc) = server(&dir, "127.0.0.1:0");
    let mut learner = Learner::connect(&grpc);
    learner.publish(0);
    let mut a0 = actor(&grpc, 0, &[]);
    let mut a1 = actor(&grpc, 1, &[]);
    let per_actor = ENVS * STEPS;

    // v0: exactly both actors' steps, ordered by (actor, slot), bit-identical to the core.
    let batch = learner.next_rollout(0, 2 * per_actor);
    assert!(!batch.timed_out);
    let s = STEPS as u32;
    assert_eq!(
        layout(&batch),
        vec![(0, vec![0, 1], s, 0, 0), (1, vec![2, 3], s, 0, 0)]
    );
    let want0 = expected_chunks(&learner, 0, &[0, 1]);
    let want1 = expected_chunks(&learner, 1, &[0, 1]);
    assert_eq!(batch.chunks[0].encode_to_vec(), want0[0]);
    assert_eq!(batch.chunks[1].encode_to_vec(), want1[0]);

    // Sync: the actors wait for v1 and then send its rollout.
    learner.publish(1);
    let batch = learner.next_rollout(1, 2 * per_actor);
    assert_eq!(
        layout(&batch),
        vec![(0, vec![0, 1], s, 1, 1), (1, vec![2, 3], s, 1, 1)]
    );
    assert_eq!(batch.chunks[0].encode_to_vec(), want0[1]);
    assert_eq!(batch.chunks[1].encode_to_vec(), want1[1]);
    assert_eq!(a0.event("rollout")["policy_version"], 0);

    // kill -9 actor 1: actor 0 still delivers its share of v2.
    a1.kill();
    learner.publish(2);
    let batch = learner.next_rollout(2, per_actor);
    assert_eq!(layout(&batch), vec![(0, vec![0, 1], s, 2, 2)]);

    // A restarted actor 1 joins at the newest version with a fresh sequence.
    let mut a1 = actor(&grpc, 1, &[]);
    assert_eq!(a1.event("weights")["version"], 2);
    // Asked for v2 again before anything new of v2 is queued, the server would hand the v2
    // batch it handed last (what a learner restarted from its checkpoint needs), so wait
    // for the server's acknowledgement of actor 1's v2 rollout first.
    assert_eq!(a1.event("rollout")["policy_version"], 2);
    let batch = learner.next_rollout(2, per_actor);
    assert_eq!(layout(&batch), vec![(1, vec![2, 3], s, 2, 0)]);
    learner.publish(3);
    let batch = learner.next_rollout(3, 2 * per_actor);
    assert_eq!(
        layout(&batch),
        vec![(0, vec![0, 1], s, 3, 3), (1, vec![2, 3], s, 3, 1)]
    );
    // Heartbeats report the frames sent so far (wait for one sent after a rollout).
    let beat = loop {
        let beat = a1.event("heartbeat");
        if beat["frames"].as_u64().unwrap() > 0 {
            break beat;
        }
    };
    assert_eq!(beat["weights_version"], 3);
    let stats = learner.stats();
    assert_eq!(stats.weights_version, 3);
    assert!(stats.frames >= beat["frames"].as_u64().unwrap());
    assert!(stats.actors_alive >= 1);
    // Finished episodes went to the demos table (Empty-5x5 times out at 100 steps; the
    // five rollouts above took 80 steps per env, so a random policy may not have ended one:
    // only check that whatever the server holds is online data of this task).
    assert!(stats.demo_rows >= stats.demo_episodes);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_actor_started_before_its_server_connects_once_it_is_up() {
    let dir = scratch("early");
    // A port a server had: nothing listens on it once that server is gone.
    let (mut gone, grpc) = server(&dir.join("gone"), "127.0.0.1:0");
    gone.kill();
    let listen = listen_address(&grpc);
    let mut early = actor(&grpc, 0, &["--max-rollouts", "1"]);
    // It retries with backoff while nothing listens.
    let down = early.event("disconnected");
    assert!(down["retry_in_ms"].as_u64().unwrap() >= 100, "{down}");
    let (_server, grpc_up) = server(&dir, &listen);
    assert_eq!(grpc_up, grpc);
    let mut learner = Learner::connect(&grpc);
    learner.publish(0);
    let batch = learner.next_rollout(0, ENVS * STEPS);
    assert_eq!(layout(&batch), vec![(0, vec![0, 1], STEPS as u32, 0, 0)]);
    // --max-rollouts 1: it stops cleanly and reports what it sent.
    let stopped = early.event("stopped");
    assert_eq!(stopped["report"]["rollouts"], 1, "{stopped}");
    assert_eq!(stopped["report"]["frames"], (ENVS * STEPS) as u64);
    assert!(early.0.child.wait().unwrap().success());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn evaluator_reports_test_return_and_success_on_test_levels() {
    let dir = scratch("eval");
    let (_server, grpc) = server(&dir, "127.0.0.1:0");
    let mut learner = Learner::connect(&grpc);
    learner.publish(5);
    let mut evaluator = actor(
        &grpc,
        9,
        &[
            "--evaluator",
            "--test-levels",
            "1000..1010",
            "--eval-episodes",
            "2",
            "--max-evaluations",
            "1",
        ],
    );
    let evaluation = evaluator.event("evaluation");
    assert_eq!(evaluation["policy_version"], 5);
    assert_eq!(evaluation["episodes"], (2 * ENVS) as u64);
    let levels = evaluation["levels"].as_array().unwrap();
    assert_eq!(levels.len(), 2 * ENVS);
    assert!(
        levels
            .iter()
            .all(|l| (1000..1010).contains(&l.as_u64().unwrap())),
        "{evaluation}"
    );
    let success = evaluation["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&success));
    assert!(evaluation["mean_return"].as_f64().unwrap() >= 0.0);
    evaluator.event("stopped");
    assert!(evaluator.0.child.wait().unwrap().success());
    // The evaluator sends nothing to the training tables, only its report (ReportEvaluation),
    // which the server keeps for the learner's metrics rows.
    let stats = learner.stats();
    assert_eq!(stats.rollout_chunks_queued, 0);
    let reported = stats.latest_evaluation.expect("the evaluator reported");
    assert_eq!(reported.actor_id, 9);
    assert_eq!(reported.policy_version, 5);
    assert_eq!(reported.episodes, (2 * ENVS) as u64);
    assert_eq!(
        Some(reported.mean_return),
        evaluation["mean_return"].as_f64()
    );
    assert_eq!(
        Some(reported.success_rate),
        evaluation["success_rate"].as_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_actor_arguments_exit_with_code_2() {
    bad_arguments_exit_with_code_2(
        "actor",
        &[
            &["--task", "NoSuchTask"],
            &["--task", TASK, "--envs", "0"],
            &["--task", TASK, "--evaluator", "--test-levels", "10..20"],
            &["--task", TASK, "--train-levels", "5..5"],
            &["--task", TASK, "--test-levels", "100000..100010"],
            &["--task", TASK, "--shm", "shm://uplink"],
        ],
    );
}

#[test]
fn actors_reconnect_after_the_server_is_killed_and_restarted() {
    let dir = scratch("restart");
    let (mut server1, grpc) = server(&dir, "127.0.0.1:0");
    let listen = listen_address(&grpc);
    let mut learner = Learner::connect(&grpc);
    learner.publish(0);
    let mut a0 = actor(&grpc, 0, &[]);
    assert_eq!(a0.event("connected")["connection"], 1);
    let batch = learner.next_rollout(0, ENVS * STEPS);
    assert_eq!(layout(&batch), vec![(0, vec![0, 1], STEPS as u32, 0, 0)]);

    server1.kill();
    let down = a0.event("disconnected");
    assert!(down["retry_in_ms"].as_u64().unwrap() >= 100, "{down}");
    let (_server2, grpc2) = server(&dir, &listen);
    assert_eq!(grpc2, grpc);
    let mut learner = Learner::connect(&grpc);
    learner.publish(1);
    // The actor comes back on its own, takes the new weights and continues its sequence.
    assert_eq!(a0.event("connected")["connection"], 2);
    let batch = learner.next_rollout(1, ENVS * STEPS);
    assert_eq!(layout(&batch), vec![(0, vec![0, 1], STEPS as u32, 1, 1)]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A shm uplink name no other test or run on this host uses.
fn shm_name(test: &str) -> String {
    format!("hs-actor-{test}-{}", std::process::id())
}

#[test]
fn an_actor_over_shm_sends_the_same_chunks_as_over_grpc() {
    let dir = scratch("shm-sync");
    let name = shm_name("sync");
    let (_server, grpc) = server_with(&dir, "127.0.0.1:0", &["--shm", &name]);
    let mut learner = Learner::connect(&grpc);
    learner.publish(0);
    let mut a0 = actor(&grpc, 0, &["--shm", &name, "--max-rollouts", "2"]);
    let expected = expected_chunks(&learner, 0, &[0, 1]);
    let batch = learner.next_rollout(0, ENVS * STEPS);
    assert_eq!(layout(&batch), vec![(0, vec![0, 1], STEPS as u32, 0, 0)]);
    assert_eq!(
        batch.chunks[0].encode_to_vec(),
        expected[0],
        "bit-identical to gRPC"
    );
    learner.publish(1);
    let batch = learner.next_rollout(1, ENVS * STEPS);
    assert_eq!(layout(&batch), vec![(0, vec![0, 1], STEPS as u32, 1, 1)]);
    assert_eq!(batch.chunks[0].encode_to_vec(), expected[1]);
    // Acknowledged through heartbeats: the report counts both rollouts and every episode.
    let stopped = a0.event("stopped");
    assert_eq!(stopped["report"]["rollouts"], 2, "{stopped}");
    assert_eq!(stopped["report"]["connections"], 1, "{stopped}");
    let stats = learner.stats();
    assert_eq!(
        stopped["report"]["episodes"].as_u64().unwrap(),
        stats.demo_episodes,
        "{stopped} {stats:?}"
    );
    assert!(a0.0.child.wait().unwrap().success());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_actor_over_shm_loses_and_repeats_nothing_through_a_server_kill() {
    let dir = scratch("shm-restart");
    let name = shm_name("restart");
    // Async on both ends: the server puts online episodes into the table as they arrive
    // (sync mode stages them for their version's commit), so its stats count them all.
    let config = dir.join("server.toml");
    std::fs::write(&config, "[rollouts]\nmode = \"async\"\n").unwrap();
    let server_args = ["--shm", name.as_str(), "--config", config.to_str().unwrap()];
    let (mut server1, grpc) = server_with(&dir, "127.0.0.1:0", &server_args);
    let listen = listen_address(&grpc);
    let mut learner = Learner::connect(&grpc);
    learner.publish(0);
    // Async: it streams rollout after rollout with version 0, never waiting for the learner.
    let rollouts: u64 = 60;
    let max = rollouts.to_string();
    let mut a0 = actor(
        &grpc,
        0,
        &["--shm", &name, "--mode", "async", "--max-rollouts", &max],
    );
    for _ in 0..10 {
        a0.event("rollout");
    }
    // kill -9 while the actor streams; a new server on the same address, data dir and shm
    // name restores the demos table from its log and the uplink ledger.
    server1.kill();
    a0.event("disconnected");
    let (_server2, grpc2) = server_with(&dir, &listen, &server_args);
    assert_eq!(grpc2, grpc);
    assert_eq!(a0.event("connected")["connection"], 2);
    let stopped = a0.event("stopped");
    let report = &stopped["report"];
    assert_eq!(report["rollouts"], rollouts, "{stopped}");
    assert_eq!(
        report["frames"],
        rollouts * (ENVS * STEPS) as u64,
        "{stopped}"
    );
    // Every episode the actor counts as accepted is in the table exactly once: none lost
    // with the killed server, none applied twice by the resend after the restart.
    let mut learner = Learner::connect(&grpc);
    let stats = learner.stats();
    let episodes = report["episodes"].as_u64().unwrap();
    assert!(episodes > 0, "{stopped}");
    assert_eq!(episodes, stats.demo_episodes, "{stopped} {stats:?}");
    assert!(a0.0.child.wait().unwrap().success());
    let _ = std::fs::remove_dir_all(&dir);
}
