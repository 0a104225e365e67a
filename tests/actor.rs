//! Actors as real processes against a real buffer server: `headstart buffer-server` plus
//! `headstart actor` processes, with this test acting as the learner over gRPC (publish
//! weights, take `NextRollout(v)`). Covers sync hand-over ordered by (actor, slot), chunks
//! bit-identical to the in-process rollout core, `kill -9` of an actor and its rejoin, an
//! actor started before its server, and an evaluator on test levels; and the same actor
//! over the server's shared-memory uplink (`--shm`), through a `kill -9` of the server.

use std::path::{Path, PathBuf};

use candle_core::Device;
use headstart_actor::{ActorConfig, Slots, build_env, collect_rollout, slot_rng};
use headstart_envs::minigrid::SeedRange;
use headstart_policy::{ModelSpec, Params, encode_weights};
use headstart_proto::MAX_MESSAGE_BYTES;
use headstart_proto::v1::buffer_server_client::BufferServerClient;
use headstart_proto::v1::{
    NextRolloutRequest, RolloutBatch, StatsReply, StatsRequest, WeightsChunk,
};
use headstart_transport::probe::PeerProcess;
use prost::Message;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde_json::Value;
use tonic::transport::Channel;

const EXE: &str = env!("CARGO_BIN_EXE_headstart");
const TASK: &str = "MiniGrid-Empty-5x5-v0";
const ENVS: usize = 2;
const STEPS: usize = 16;
const SEED: u64 = 3;

/// A child process killed (SIGKILL) when dropped, so a failing test leaves nothing behind.
struct Proc(PeerProcess);

impl Proc {
    fn spawn(args: &[&str]) -> Proc {
        Proc(PeerProcess::spawn(Path::new(EXE), args).unwrap())
    }

    fn event(&mut self, event: &str) -> Value {
        self.0.next_event(event).unwrap()
    }

    fn kill(&mut self) {
        let _ = self.0.child.kill();
        let _ = self.0.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

fn scratch(test: &str) -> PathBuf {
    let dir =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("actor-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn free_address() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.local_addr().unwrap().to_string()
}

/// Starts a buffer server on `listen` and returns it with its `grpc://` address.
fn server(dir: &Path, listen: &str) -> (Proc, String) {
    server_with(dir, listen, &[])
}

/// [`server`] with extra arguments (`--shm NAME`).
fn server_with(dir: &Path, listen: &str, extra: &[&str]) -> (Proc, String) {
    let data = dir.join("data");
    let mut args = vec![
        "buffer-server",
        "--listen",
        listen,
        "--data-dir",
        data.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let mut server = Proc::spawn(&args);
    let ready = server.event("ready");
    let grpc = ready["grpc"].as_str().unwrap().to_owned();
    (server, grpc)
}

fn actor(grpc: &str, actor_id: u32, extra: &[&str]) -> Proc {
    actor_with_steps(grpc, actor_id, STEPS, extra)
}

fn actor_with_steps(grpc: &str, actor_id: u32, steps: usize, extra: &[&str]) -> Proc {
    let id = actor_id.to_string();
    let envs = ENVS.to_string();
    let steps = steps.to_string();
    let seed = SEED.to_string();
    let mut args = vec![
        "actor",
        "--server",
        grpc,
        "--task",
        TASK,
        "--envs",
        &envs,
        "--actor-id",
        &id,
        "--seed",
        &seed,
        "--steps",
        &steps,
        "--train-levels",
        "0..50",
        "--heartbeat-ms",
        "200",
    ];
    args.extend_from_slice(extra);
    Proc::spawn(&args)
}

/// The test's stand-in for the learner.
struct Learner {
    runtime: tokio::runtime::Runtime,
    client: BufferServerClient<Channel>,
    spec: ModelSpec,
    params: Params,
}

impl Learner {
    fn connect(grpc: &str) -> Learner {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let uri = grpc.replace("grpc://", "http://");
        let client = runtime
            .block_on(BufferServerClient::connect(uri))
            .unwrap()
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES);
        let spec = ModelSpec::minigrid();
        let params = Params::init(&spec, &mut Pcg64::seed_from_u64(99), &Device::Cpu).unwrap();
        Learner {
            runtime,
            client,
            spec,
            params,
        }
    }

    fn weights(&self, version: u64) -> Vec<u8> {
        encode_weights(&self.spec, version, &self.params.tensor_map()).unwrap()
    }

    /// Publishes `version` in 64 KiB chunks.
    fn publish(&mut self, version: u64) {
        let blob = self.weights(version);
        let total_len = blob.len() as u64;
        let chunks: Vec<WeightsChunk> = blob
            .chunks(64 << 10)
            .enumerate()
            .map(|(i, data)| WeightsChunk {
                version,
                model_spec: (i == 0).then(|| headstart_proto::v1::ModelSpec {
                    architecture: "minigrid-mlp".into(),
                    ..Default::default()
                }),
                offset: (i * (64 << 10)) as u64,
                total_len,
                data: data.to_vec().into(),
            })
            .collect();
        assert!(chunks.len() > 1, "the weights travel in several chunks");
        let ack = self
            .runtime
            .block_on(self.client.publish_weights(tokio_stream::iter(chunks)))
            .unwrap()
            .into_inner();
        assert_eq!(ack.version, version);
    }

    fn next_rollout(&mut self, version: u64, steps: usize) -> RolloutBatch {
        let request = NextRolloutRequest {
            version,
            steps: steps as u32,
            timeout_ms: 120_000,
        };
        self.runtime
            .block_on(self.client.next_rollout(request))
            .unwrap()
            .into_inner()
    }

    fn stats(&mut self) -> StatsReply {
        self.runtime
            .block_on(self.client.stats(StatsRequest {}))
            .unwrap()
            .into_inner()
    }
}

/// (actor, slots, num_steps, version, sequence) of every chunk.
fn layout(batch: &RolloutBatch) -> Vec<(u32, Vec<u32>, u32, u64, u64)> {
    batch
        .chunks
        .iter()
        .map(|c| {
            (
                c.actor_id,
                c.env_slots.clone(),
                c.num_steps,
                c.policy_version,
                c.sequence,
            )
        })
        .collect()
}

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
    let listen = free_address();
    let grpc = format!("grpc://{listen}");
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
    for args in [
        &["--task", "NoSuchTask"][..],
        &["--task", TASK, "--envs", "0"],
        &["--task", TASK, "--evaluator", "--test-levels", "10..20"],
        &["--task", TASK, "--train-levels", "5..5"],
        &["--task", TASK, "--test-levels", "100000..100010"],
        &["--task", TASK, "--shm", "shm://uplink"],
    ] {
        let mut full = vec!["actor", "--server", "grpc://127.0.0.1:1"];
        full.extend_from_slice(args);
        let out = std::process::Command::new(EXE)
            .args(&full)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{full:?}: {out:?}");
    }
}

#[test]
fn actors_reconnect_after_the_server_is_killed_and_restarted() {
    let dir = scratch("restart");
    let listen = free_address();
    let (mut server1, grpc) = server(&dir, &listen);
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
    let mut learner = Proc::spawn(&[
        "learner",
        "--server",
        &grpc,
        "--task",
        TASK,
        "--steps-per-update",
        &per_update.to_string(),
        "--updates",
        "3",
        "--seed",
        "1",
        "--bc-batches",
        "2",
        "--bc-batch-size",
        "32",
        "--run-dir",
        run_dir.to_str().unwrap(),
    ]);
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
    for args in [
        &["--task", "NoSuchTask"][..],
        &["--task", TASK, "--steps-per-update", "10"],
        &["--task", TASK, "--bc-batch-size", "0"],
    ] {
        let mut full = vec!["learner", "--server", "grpc://127.0.0.1:1"];
        full.extend_from_slice(args);
        let out = std::process::Command::new(EXE)
            .args(&full)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{full:?}: {out:?}");
    }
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
    let per_update = (actors as usize * ENVS * steps).to_string();
    let updates_arg = updates.to_string();
    let mut learner = Proc::spawn(&[
        "learner",
        "--server",
        &grpc,
        "--task",
        TASK,
        "--steps-per-update",
        &per_update,
        "--updates",
        &updates_arg,
        "--bc-batches",
        bc_batches,
        "--bc-batch-size",
        "32",
    ]);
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
    let listen = free_address();
    // Async on both ends: the server puts online episodes into the table as they arrive
    // (sync mode stages them for their version's commit), so its stats count them all.
    let config = dir.join("server.toml");
    std::fs::write(&config, "[rollouts]\nmode = \"async\"\n").unwrap();
    let server_args = ["--shm", name.as_str(), "--config", config.to_str().unwrap()];
    let (mut server1, grpc) = server_with(&dir, &listen, &server_args);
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
