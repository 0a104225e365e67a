//! The buffer server as a real process: the Python grpcio client submitting a bot dataset,
//! `demos stats --server`, `kill -9` at arbitrary moments and restart, the shm uplink,
//! Prometheus metrics and CLI bad input.
//!
//! Python comes from `HEADSTART_PYTHON` (default `<workspace>/.venv/bin/python`); the test
//! fails, not skips, when it is missing.

mod common;

use common::{python, scratch, workspace};

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdout, Command, Output, Stdio};
use std::time::Duration;

use headstart_proto::v1::{
    BulkMessage, Episode, EpisodeBatch, ExportDemosRequest, ObsDtype, ObsSpec, SnapshotRequest,
    bulk_message::Kind,
};
use headstart_transport::{Address, AnyPublisher, Publisher};
use prost::Message;
use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_headstart");

struct Server {
    child: Child,
    _stdout: BufReader<ChildStdout>,
    addr: String,
    ready: Value,
}

impl Server {
    fn start(data_dir: &Path, extra: &[&str]) -> Self {
        let mut child = Command::new(EXE)
            .args(["buffer-server", "--listen", "127.0.0.1:0", "--data-dir"])
            .arg(data_dir)
            .args(extra)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        let ready: Value = serde_json::from_str(&line)
            .unwrap_or_else(|e| panic!("server printed {line:?} instead of ready: {e}"));
        assert_eq!(ready["event"], "ready");
        let addr = ready["address"].as_str().unwrap().to_owned();
        Self {
            child,
            _stdout: stdout,
            addr,
            ready,
        }
    }

    fn grpc(&self) -> String {
        format!("grpc://{}", self.addr)
    }

    /// SIGKILL: no shutdown snapshot, no flush.
    fn kill9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// SIGTERM, then the "stopped" line and a clean exit.
    fn stop(mut self) {
        let status = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let mut rest = String::new();
        self._stdout.read_to_string(&mut rest).unwrap();
        assert!(rest.contains("\"stopped\""), "no stopped event in {rest:?}");
        assert!(self.child.wait().unwrap().success());
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn headstart(args: &[&str]) -> Output {
    Command::new(EXE).args(args).output().unwrap()
}

fn json_out(output: &Output) -> Value {
    assert!(
        output.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = String::from_utf8_lossy(&output.stdout);
    serde_json::from_str(text.lines().last().unwrap()).unwrap()
}

fn server_stats(server: &Server) -> Value {
    let mut stats = json_out(&headstart(&[
        "demos",
        "stats",
        "--server",
        &server.grpc(),
        "--json",
    ]));
    stats.as_object_mut().unwrap().remove("server");
    stats
}

fn client_script(name: &str) -> Command {
    let mut command = Command::new(python());
    command
        .current_dir(workspace().join("clients/python"))
        .arg(name);
    command
}

#[test]
fn python_client_submits_a_bot_dataset_and_stats_survive_kill_9() {
    let dir = scratch("python");
    let file = dir.join("bot.safetensors");
    let file_str = file.to_str().unwrap();
    json_out(&headstart(&[
        "demos",
        "generate",
        "--task",
        "DoorKey-5x5",
        "--episodes",
        "30",
        "--out",
        file_str,
    ]));
    let file_stats = json_out(&headstart(&["demos", "stats", file_str, "--json"]));
    let data = dir.join("data");
    let server = Server::start(&data, &[]);

    let submitted = client_script("submit_demos.py")
        .args(["--server", &server.addr, file_str])
        .output()
        .unwrap();
    let ack = json_out(&submitted);
    assert_eq!(ack["accepted"], 30);
    assert_eq!(ack["rows"], file_stats["steps"]);
    let stats = server_stats(&server);
    assert_eq!(stats["episodes"], file_stats["episodes"]);
    assert_eq!(stats["rows"], file_stats["steps"]);
    assert_eq!(stats["levels"], file_stats["levels"]);
    for key in ["mean_return", "mean_length"] {
        let (a, b) = (
            stats[key].as_f64().unwrap(),
            file_stats[key].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-6, "{key}: server {a}, file {b}");
    }

    // The recorder library: a gymnasium MiniGrid env, random actions, submitted as demos.
    let recorded = client_script("record_minigrid.py")
        .args(["--server", &server.addr, "--env", "MiniGrid-DoorKey-5x5-v0"])
        .args(["--episodes", "2", "--max-steps", "30", "--seed", "3"])
        .output()
        .unwrap();
    let recorded = json_out(&recorded);
    assert_eq!(recorded["accepted"], 2);
    // A different env is refused whole, with exit code 2, and changes nothing.
    let before = server_stats(&server);
    assert_eq!(before["episodes"], 32);
    let refused = client_script("record_minigrid.py")
        .args(["--server", &server.addr, "--env", "MiniGrid-Empty-5x5-v0"])
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("episode 0: env_id"));
    assert_eq!(server_stats(&server), before);

    server.kill9();
    let server = Server::start(&data, &[]);
    assert_eq!(server.ready["replayed_records"], 2);
    assert_eq!(server_stats(&server), before);
    // A clean stop snapshots; the next start restores from the snapshot alone.
    server.stop();
    let server = Server::start(&data, &[]);
    assert_eq!(server.ready["restored_episodes"], 32);
    assert_eq!(server.ready["replayed_records"], 0);
    assert_eq!(server_stats(&server), before);
}

/// A MiniGrid-shaped episode whose views vary with the level and step but are all cells
/// the encoding can produce (the server checks every byte).
fn demo(level: u64, steps: usize) -> Episode {
    const CELLS: [[u8; 3]; 8] = [
        [0, 0, 0],
        [1, 0, 0],
        [2, 5, 0],
        [4, 3, 2],
        [4, 1, 0],
        [5, 2, 0],
        [7, 4, 0],
        [8, 1, 0],
    ];
    let mut rewards = vec![0.0; steps];
    rewards[steps - 1] = 0.5;
    Episode {
        env_id: "MiniGrid-DoorKey-5x5-v0".into(),
        level_seed: level,
        obs_spec: Some(ObsSpec {
            shape: vec![7, 7, 3],
            dtype: ObsDtype::U8 as i32,
        }),
        observations: (0..steps * 49)
            .flat_map(|cell| CELLS[((cell as u64 * 31 + level) % 8) as usize])
            .collect::<Vec<u8>>()
            .into(),
        actions: vec![2; steps].into(),
        rewards,
        terminated: true,
        ..Episode::default()
    }
}

#[test]
fn kill_9_mid_stream_loses_nothing_acknowledged() {
    let dir = scratch("kill9");
    let config = dir.join("server.toml");
    std::fs::write(
        &config,
        "snapshot_interval_s = 1\n[demos]\ncapacity = 1000000\n",
    )
    .unwrap();
    let data = dir.join("data");
    // Synthetic demos (well-formed, but of no real level): durability, not replay, is tested.
    let extra = [
        "--config",
        config.to_str().unwrap(),
        "--verify-demos",
        "false",
    ];
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let mut acked: Vec<u64> = Vec::new();
    for round in 0..3u64 {
        let server = Server::start(&data, &extra);
        let grpc = server.grpc();
        // Four writers keep calls in flight; the kill lands wherever they are.
        let acked_now = runtime.block_on(async {
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
            for writer in 0..4u64 {
                let grpc = grpc.clone();
                let tx = tx.clone();
                tokio::spawn(async move {
                    let mut client =
                        headstart_buffer_server::client::connect(&grpc, &Default::default())
                            .await
                            .unwrap();
                    for call in 0.. {
                        let level = round * 1_000_000 + writer * 100_000 + call;
                        let episode = demo(level, 1 + (call % 20) as usize);
                        let result = if call % 3 == 0 {
                            client
                                .submit_episodes(EpisodeBatch {
                                    episodes: vec![episode],
                                })
                                .await
                                .map(|_| ())
                        } else {
                            client
                                .submit_demos(tokio_stream::iter(vec![episode]))
                                .await
                                .map(|_| ())
                        };
                        if result.is_err() || tx.send(level).is_err() {
                            return;
                        }
                        if call % 40 == 39 {
                            let _ = client.snapshot(SnapshotRequest {}).await;
                        }
                    }
                });
            }
            drop(tx);
            let mut acked = Vec::new();
            while acked.len() < 150 + 50 * round as usize {
                acked.push(rx.recv().await.unwrap());
            }
            (acked, rx)
        });
        let (mut now, mut rx) = acked_now;
        server.kill9();
        // Acks that raced the kill still count: they were replied to.
        while let Ok(level) = rx.try_recv() {
            now.push(level);
        }
        acked.extend(now);
    }
    let server = Server::start(&data, &extra);
    let grpc = server.grpc();
    let stored: Vec<u64> = runtime.block_on(async {
        let mut client = headstart_buffer_server::client::connect(&grpc, &Default::default())
            .await
            .unwrap();
        let mut stream = client
            .export_demos(ExportDemosRequest {
                max_episodes: 0,
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        let mut levels = Vec::new();
        while let Some(episode) = stream.message().await.unwrap() {
            assert_eq!(episode, demo(episode.level_seed, episode.actions.len()));
            levels.push(episode.level_seed);
        }
        levels
    });
    let stored: std::collections::HashSet<u64> = stored.into_iter().collect();
    let lost: Vec<&u64> = acked.iter().filter(|l| !stored.contains(l)).collect();
    eprintln!(
        "acknowledged {}, stored after 3 kills {}",
        acked.len(),
        stored.len()
    );
    assert!(
        lost.is_empty(),
        "{} acknowledged episodes lost: {lost:?}",
        lost.len()
    );
    assert!(stored.len() >= acked.len());
}

#[test]
fn shm_uplink_ingests_and_metrics_report_it() {
    let dir = scratch("shm");
    let metrics_port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let name = format!("bs-test-{}", std::process::id());
    let server = Server::start(
        &dir.join("data"),
        &["--shm", &name, "--metrics", &metrics_port.to_string()],
    );
    assert_eq!(server.ready["shm"], format!("shm://{name}"));
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async {
        let address: Address = format!("shm://{name}").parse().unwrap();
        let mut publisher = AnyPublisher::connect(&address, "actor-0").await.unwrap();
        for batch in 0..10u64 {
            let message = BulkMessage {
                kind: Some(Kind::Episodes(EpisodeBatch {
                    episodes: (0..5).map(|i| demo(batch * 10 + i, 8)).collect(),
                })),
                ..Default::default()
            };
            publisher
                .send(message.encode_to_vec().into())
                .await
                .unwrap();
        }
        // A bad message is dropped and counted, nothing else happens.
        publisher.send(vec![0xff, 0x01].into()).await.unwrap();
        assert_eq!(publisher.finish().await.unwrap(), 11);
    });
    // Applied asynchronously after delivery: wait (bounded) for all 50.
    let mut stats = server_stats(&server);
    for _ in 0..600 {
        if stats["episodes"] == 50 {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        stats = server_stats(&server);
    }
    assert_eq!(stats["episodes"], 50);
    assert_eq!(stats["rows"], 400);
    let mut http = std::net::TcpStream::connect(metrics_port).unwrap();
    http.write_all(b"GET /metrics HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")
        .unwrap();
    let mut body = String::new();
    http.read_to_string(&mut body).unwrap();
    assert!(body.contains("headstart_demo_rows 400"), "{body}");
    assert!(body.contains("headstart_shm_rejected_total 1"), "{body}");
}

#[test]
fn cli_bad_input_exits_with_code_2() {
    let dir = scratch("cli");
    let data = dir.join("data");
    let data = data.to_str().unwrap();
    let listen = headstart(&["buffer-server", "--listen", "nonsense", "--data-dir", data]);
    assert_eq!(listen.status.code(), Some(2));
    let config = dir.join("bad.toml");
    std::fs::write(&config, "[demos]\ncapacity = 0\n").unwrap();
    let bad_config = headstart(&[
        "buffer-server",
        "--data-dir",
        data,
        "--config",
        config.to_str().unwrap(),
    ]);
    assert_eq!(bad_config.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad_config.stderr).contains("capacity"));
    let address = headstart(&["demos", "stats", "--server", "grpc://nohost", "--json"]);
    assert_eq!(address.status.code(), Some(2));
    // A dataset the server refuses: exit 2 with the server's reason.
    let server = Server::start(&dir.join("data2"), &[]);
    let file = dir.join("empty5.safetensors");
    json_out(&headstart(&[
        "demos",
        "generate",
        "--task",
        "DoorKey-5x5",
        "--episodes",
        "3",
        "--out",
        file.to_str().unwrap(),
    ]));
    // A low-data subset: more trajectories than the file holds is refused, changing nothing;
    // then the first 2 go in.
    let too_many = headstart(&[
        "demos",
        "submit",
        file.to_str().unwrap(),
        "--server",
        &server.grpc(),
        "--trajectories",
        "4",
    ]);
    assert_eq!(too_many.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&too_many.stderr).contains("holds only 3 levels"));
    let subset = json_out(&headstart(&[
        "demos",
        "submit",
        file.to_str().unwrap(),
        "--server",
        &server.grpc(),
        "--trajectories",
        "2",
    ]));
    assert_eq!(subset["accepted"], 2, "{subset}");
    // Chosen levels: a level the file does not hold is refused by name; the third level goes in.
    let seeds = headstart_proto::dataset::DatasetReader::open(&file)
        .unwrap()
        .level_seeds()
        .to_vec();
    let absent = (0..).find(|seed| !seeds.contains(seed)).unwrap();
    let listed = |levels: String| {
        headstart(&[
            "demos",
            "submit",
            file.to_str().unwrap(),
            "--server",
            &server.grpc(),
            "--levels",
            &levels,
        ])
    };
    let missing = listed(format!("{},{absent}", seeds[2]));
    assert_eq!(missing.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(
        stderr.contains(&format!("no trajectory on level {absent}")),
        "{stderr}"
    );
    let twice = listed(format!("{0},{0}", seeds[2]));
    assert_eq!(twice.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&twice.stderr).contains("listed twice"));
    let third = json_out(&listed(seeds[2].to_string()));
    assert_eq!(third["accepted"], 1, "{third}");
    let other = dir.join("other.safetensors");
    json_out(&headstart(&[
        "demos",
        "generate",
        "--task",
        "Empty-5x5",
        "--episodes",
        "2",
        "--out",
        other.to_str().unwrap(),
    ]));
    let refused = headstart(&[
        "demos",
        "submit",
        other.to_str().unwrap(),
        "--server",
        &server.grpc(),
    ]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("episode 0: env_id"));
}

#[test]
fn weights_reach_a_local_actor_over_shm() {
    use headstart_proto::v1::{ModelSpec, WatchWeightsRequest, WeightsChunk};
    use headstart_transport::{AnySubscriber, Subscriber};

    let dir = scratch("shm-weights");
    let server = Server::start(&dir.join("data"), &[]);
    let grpc = server.grpc();
    let name = format!("bs-weights-{}", std::process::id());
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async {
        let mut actor_side = AnySubscriber::bind(&format!("shm://{name}").parse().unwrap())
            .await
            .unwrap();
        let mut client = headstart_buffer_server::client::connect(&grpc, &Default::default())
            .await
            .unwrap();
        // The gRPC stream only registers the actor; it carries no messages.
        let _registration = client
            .watch_weights(WatchWeightsRequest {
                after_version: 0,
                shm_subscriber: name.clone(),
            })
            .await
            .unwrap()
            .into_inner();
        for version in 0..2u64 {
            let blob: Vec<u8> = (0..2_300_000u64)
                .map(|i| ((i * 7 + version) % 253) as u8)
                .collect();
            let chunks: Vec<WeightsChunk> = blob
                .chunks(1 << 20)
                .enumerate()
                .map(|(i, data)| WeightsChunk {
                    version,
                    model_spec: (i == 0).then(|| ModelSpec {
                        architecture: "minigrid-mlp".into(),
                        ..ModelSpec::default()
                    }),
                    offset: (i << 20) as u64,
                    total_len: blob.len() as u64,
                    data: data.to_vec().into(),
                })
                .collect();
            client
                .publish_weights(tokio_stream::iter(chunks))
                .await
                .unwrap();
            let mut received = Vec::new();
            while received.len() < blob.len() {
                let envelope = actor_side.recv().await.unwrap();
                let chunk = WeightsChunk::decode(envelope.payload).unwrap();
                assert_eq!(chunk.version, version);
                assert_eq!(chunk.offset, received.len() as u64);
                received.extend_from_slice(&chunk.data);
            }
            assert_eq!(received, blob);
        }
    });
}

/// The token read from a file (not argv, which `ps` shows), on the server and on a client:
/// a submit without it or with another file's is refused and the table stays empty; with
/// it, the dataset goes in; an empty token file is bad input.
#[test]
fn a_token_read_from_a_file_guards_every_write() {
    let dir = scratch("token-file");
    let token = dir.join("token");
    let other = dir.join("other");
    let empty = dir.join("empty");
    std::fs::write(&token, "s3cret\n").unwrap();
    std::fs::write(&other, "s3cre\n").unwrap();
    std::fs::write(&empty, "\n").unwrap();
    let server = Server::start(
        &dir.join("data"),
        &["--token-file", token.to_str().unwrap()],
    );
    let dataset = workspace().join("data/O1Dlhb_bot.safetensors");
    let grpc = server.grpc();
    let submit = |extra: &[&str]| {
        let mut args = vec![
            "demos",
            "submit",
            dataset.to_str().unwrap(),
            "--server",
            &grpc,
        ];
        args.extend_from_slice(extra);
        headstart(&args)
    };
    for extra in [&[][..], &["--token-file", other.to_str().unwrap()]] {
        let refused = submit(extra);
        let stderr = String::from_utf8_lossy(&refused.stderr);
        assert!(!refused.status.success(), "{extra:?}: {stderr}");
        assert!(stderr.contains("token"), "{extra:?}: {stderr}");
        assert_eq!(server_stats(&server)["episodes"], 0, "{extra:?}");
    }
    let accepted = submit(&["--token-file", token.to_str().unwrap()]);
    assert!(accepted.status.success(), "{accepted:?}");
    assert_eq!(server_stats(&server)["episodes"], 64);
    let bad = headstart(&[
        "buffer-server",
        "--listen",
        "127.0.0.1:0",
        "--data-dir",
        dir.join("data2").to_str().unwrap(),
        "--token-file",
        empty.to_str().unwrap(),
    ]);
    assert_eq!(bad.status.code(), Some(2), "{bad:?}");
    assert!(String::from_utf8_lossy(&bad.stderr).contains("holds no token"));
    server.stop();
}

/// Demos are replayed on their levels by default: the bundled bot dataset goes in, the same
/// episode with one action changed is refused with INVALID_ARGUMENT naming the episode and
/// step where the replay departs, and so is an episode of all-255 bytes; neither changes
/// the table. `--verify-demos false` accepts the changed one.
#[test]
fn demos_that_do_not_replay_on_their_level_are_refused() {
    use headstart_buffer_server::demos::dataset::{demo_message, episode_header};
    let dir = scratch("replay");
    let mut reader = headstart_proto::dataset::DatasetReader::open(
        workspace().join("data/O1Dlhb_bot.safetensors"),
    )
    .unwrap();
    let header = episode_header(reader.metadata());
    let demos: Vec<Episode> = reader
        .episodes()
        .map(|e| demo_message(&header, e.unwrap()))
        .collect();
    // Episode 3 with its action at step 2 changed: every byte still a valid view.
    let mut changed = demos[3].clone();
    let mut actions = changed.actions.to_vec();
    actions[2] = (actions[2] + 1) % 7;
    changed.actions = actions.into();
    let mut poisoned = demos[4].clone();
    poisoned.observations = vec![255u8; poisoned.observations.len()].into();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let submit = |grpc: &str, episodes: Vec<Episode>| {
        runtime.block_on(async {
            let mut client = headstart_buffer_server::client::connect(grpc, &Default::default())
                .await
                .unwrap();
            client.submit_demos(tokio_stream::iter(episodes)).await
        })
    };
    let server = Server::start(&dir.join("data"), &[]);
    let grpc = server.grpc();
    let before = server_stats(&server);
    let refused = submit(&grpc, vec![demos[0].clone(), changed.clone()]).unwrap_err();
    assert_eq!(refused.code(), tonic::Code::InvalidArgument);
    assert!(
        refused.message().starts_with("episode 1, step ")
            && refused.message().contains("does not replay"),
        "{}",
        refused.message()
    );
    let refused = submit(&grpc, vec![poisoned]).unwrap_err();
    assert_eq!(refused.code(), tonic::Code::InvalidArgument);
    assert!(
        refused
            .message()
            .starts_with("episode 0, step 0, view cell"),
        "{}",
        refused.message()
    );
    assert_eq!(
        server_stats(&server),
        before,
        "refused calls change nothing"
    );
    submit(&grpc, demos.clone()).unwrap();
    assert_eq!(server_stats(&server)["episodes"], 64);
    server.stop();
    let unverified = Server::start(&dir.join("data2"), &["--verify-demos", "false"]);
    submit(&unverified.grpc(), vec![changed]).unwrap();
    assert_eq!(server_stats(&unverified)["episodes"], 1);
    unverified.stop();
}
