//! The gRPC service over a real socket (server in-process, tonic client): validation,
//! all-or-nothing, concurrent writers, auth, weights broadcast, rollouts, restart.

mod common;

use std::path::Path;
use std::time::Duration;

use common::{ENV, episode};
use headstart_buffer_server::config::{RolloutMode, ServerConfig};
use headstart_buffer_server::server::{self, ServerOptions};
use headstart_proto::MAX_MESSAGE_BYTES;
use headstart_proto::v1::buffer_server_client::BufferServerClient;
use headstart_proto::v1::{
    Episode, EpisodeBatch, ModelSpec, NextRolloutRequest, ObsDtype, ObsSpec, RolloutChunk,
    SampleDemosRequest, StatsReply, StatsRequest, WatchWeightsRequest, WeightsChunk,
};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use tonic::Code;
use tonic::transport::Channel;

struct Running {
    client: BufferServerClient<Channel>,
    addr: String,
    shutdown: CancellationToken,
    task: JoinHandle<()>,
}

impl Running {
    async fn stop(self) {
        self.shutdown.cancel();
        self.task.await.unwrap();
    }
}

async fn start(dir: &Path, config: ServerConfig) -> Running {
    let shutdown = CancellationToken::new();
    let options = ServerOptions {
        data_dir: dir.to_owned(),
        config,
        shm: None,
    };
    let ready = server::prepare(&options, shutdown.clone()).await.unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = format!("http://{}", listener.local_addr().unwrap());
    let task = tokio::spawn(async move { server::serve(ready, listener).await.unwrap() });
    let client = connect(&addr).await;
    Running {
        client,
        addr,
        shutdown,
        task,
    }
}

async fn connect(addr: &str) -> BufferServerClient<Channel> {
    BufferServerClient::connect(addr.to_owned())
        .await
        .unwrap()
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES)
}

async fn stats(client: &mut BufferServerClient<Channel>) -> StatsReply {
    client.stats(StatsRequest {}).await.unwrap().into_inner()
}

/// Each validation rule, one bad episode at index 1 behind a good one at index 0.
fn bad_cases() -> Vec<(&'static str, Episode, &'static str)> {
    let good = episode(1, &[1, 2, 3], 1.0);
    let mut cases = Vec::new();
    let mut e = good.clone();
    e.env_id = "MiniGrid-Other-v0".into();
    cases.push(("env id", e, "episode 1: env_id \"MiniGrid-Other-v0\""));
    let mut e = good.clone();
    e.env_id.clear();
    cases.push(("empty env id", e, "episode 1: env_id is empty"));
    let mut e = good.clone();
    e.obs_spec.as_mut().unwrap().shape = vec![2];
    cases.push(("obs shape", e, "episode 1: obs_spec.shape [2]"));
    let mut e = good.clone();
    e.obs_spec.as_mut().unwrap().dtype = ObsDtype::Unspecified as i32;
    cases.push(("dtype", e, "episode 1: obs_spec.dtype"));
    let mut e = good.clone();
    e.obs_spec = None;
    cases.push(("missing spec", e, "episode 1: obs_spec is missing"));
    let mut e = good.clone();
    e.actions = vec![0u8, 9, 0].into();
    cases.push(("action range", e, "episode 1, step 1: action 9 out of range 0..7"));
    let mut e = good.clone();
    e.rewards[2] = f32::NAN;
    cases.push(("finite rewards", e, "episode 1, step 2: reward NaN is not finite"));
    let mut e = good.clone();
    e.rewards.pop();
    cases.push(("reward count", e, "episode 1: 2 rewards for 3 actions"));
    let mut e = good.clone();
    e.observations = vec![1u8, 2].into();
    cases.push(("obs length", e, "episode 1: observations hold 2 bytes"));
    let mut e = good.clone();
    e.actions = Vec::new().into();
    e.rewards.clear();
    e.observations = Vec::new().into();
    cases.push(("empty episode", e, "episode 1: no steps"));
    cases.push(("default message", Episode::default(), "episode 1: env_id is empty"));
    let long: Vec<u8> = vec![1; 11];
    cases.push(("size limit", episode(1, &long, 1.0), "episode 1: 11 steps, more than the limit of 10"));
    cases
}

#[tokio::test]
async fn every_bad_input_is_rejected_whole_with_what_and_where() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::default();
    config.validation.max_episode_steps = 10;
    let mut server = start(dir.path(), config).await;
    let client = &mut server.client;
    // Fix the schema with one accepted episode.
    client
        .submit_episodes(EpisodeBatch {
            episodes: vec![episode(0, &[1, 2], 0.5)],
        })
        .await
        .unwrap();
    let before = stats(client).await;
    for (rule, bad, message) in bad_cases() {
        let batch = vec![episode(1, &[4, 5, 6], 1.0), bad];
        let status = client
            .submit_episodes(EpisodeBatch {
                episodes: batch.clone(),
            })
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{rule}: {status:?}");
        assert!(status.message().contains(message), "{rule}: {:?}", status.message());
        let status = client
            .submit_demos(tokio_stream::iter(batch))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{rule} (demos): {status:?}");
        assert!(status.message().contains(message), "{rule} (demos): {:?}", status.message());
        assert_eq!(stats(client).await, before, "{rule} changed the table");
    }
    // Empty calls.
    let status = client.submit_episodes(EpisodeBatch::default()).await.unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let status = client
        .submit_demos(tokio_stream::iter(Vec::<Episode>::new()))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let status = client.submit_rollouts(RolloutChunk::default()).await.unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let status = client
        .sample_demos(SampleDemosRequest { batch_size: 0, seed: 0 })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert_eq!(stats(client).await, before);
    server.stop().await;
}

#[tokio::test]
async fn sixteen_concurrent_writers_lose_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::default();
    config.demos.capacity = 1_000_000;
    let mut server = start(dir.path(), config).await;
    let mut writers = Vec::new();
    for w in 0..16u64 {
        let addr = server.addr.clone();
        writers.push(tokio::spawn(async move {
            let mut client = connect(&addr).await;
            let mut rows = 0;
            for call in 0..10u64 {
                let level = w * 100 + call;
                let obs: Vec<u8> = (0..(1 + call as u8)).collect();
                rows += obs.len() as u64;
                let demo = episode(level, &obs, 0.5);
                if call % 2 == 0 {
                    client.submit_demos(tokio_stream::iter(vec![demo])).await.unwrap();
                } else {
                    client
                        .submit_episodes(EpisodeBatch { episodes: vec![demo] })
                        .await
                        .unwrap();
                }
            }
            rows
        }));
    }
    let mut rows = 0;
    for writer in writers {
        rows += writer.await.unwrap();
    }
    let after = stats(&mut server.client).await;
    assert_eq!(after.demo_episodes, 160);
    assert_eq!(after.demo_rows, rows);
    assert_eq!(after.demo_levels, 160);
    server.stop().await;
    // And all of it is still there after a restart.
    let mut server = start(dir.path(), ServerConfig { demos: after_config(), ..ServerConfig::default() }).await;
    assert_eq!(stats(&mut server.client).await.demo_rows, rows);
    server.stop().await;
}

fn after_config() -> headstart_buffer_server::config::DemosConfig {
    headstart_buffer_server::config::DemosConfig {
        capacity: 1_000_000,
        ..Default::default()
    }
}

#[tokio::test]
async fn write_rpcs_need_the_token_reads_do_not() {
    let dir = tempfile::tempdir().unwrap();
    let config = ServerConfig {
        auth_token: Some("s3cret".into()),
        ..ServerConfig::default()
    };
    let mut server = start(dir.path(), config).await;
    let status = server
        .client
        .submit_episodes(EpisodeBatch {
            episodes: vec![episode(0, &[1], 1.0)],
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::Unauthenticated);
    let mut request = tonic::Request::new(EpisodeBatch {
        episodes: vec![episode(0, &[1], 1.0)],
    });
    request
        .metadata_mut()
        .insert("authorization", "Bearer wrong".parse().unwrap());
    assert_eq!(
        server.client.submit_episodes(request).await.unwrap_err().code(),
        Code::Unauthenticated
    );
    let mut request = tonic::Request::new(EpisodeBatch {
        episodes: vec![episode(0, &[1], 1.0)],
    });
    request
        .metadata_mut()
        .insert("authorization", "Bearer s3cret".parse().unwrap());
    server.client.submit_episodes(request).await.unwrap();
    assert_eq!(stats(&mut server.client).await.demo_episodes, 1);
    server.stop().await;
}

fn weights_chunks(version: u64, blob: &[u8], piece: usize) -> Vec<WeightsChunk> {
    blob.chunks(piece)
        .enumerate()
        .map(|(i, data)| WeightsChunk {
            version,
            model_spec: (i == 0).then(|| ModelSpec {
                architecture: "minigrid-mlp".into(),
                num_actions: 7,
                ..ModelSpec::default()
            }),
            offset: (i * piece) as u64,
            total_len: blob.len() as u64,
            data: data.to_vec().into(),
        })
        .collect()
}

async fn next_weights(
    stream: &mut tonic::Streaming<WeightsChunk>,
) -> (u64, Vec<u8>) {
    let mut data = Vec::new();
    let first = stream.message().await.unwrap().unwrap();
    assert!(first.model_spec.is_some());
    let (version, total) = (first.version, first.total_len);
    data.extend_from_slice(&first.data);
    while (data.len() as u64) < total {
        let chunk = stream.message().await.unwrap().unwrap();
        assert_eq!(chunk.offset, data.len() as u64);
        data.extend_from_slice(&chunk.data);
    }
    (version, data)
}

#[tokio::test]
async fn weights_are_published_in_chunks_and_streamed_to_every_watcher() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = start(dir.path(), ServerConfig::default()).await;
    let blob_v0: Vec<u8> = (0..(2_500_000u32)).map(|i| (i % 251) as u8).collect();
    let ack = server
        .client
        .publish_weights(tokio_stream::iter(weights_chunks(0, &blob_v0, 700_000)))
        .await
        .unwrap();
    assert_eq!(ack.into_inner().version, 0);
    let mut watchers = Vec::new();
    for _ in 0..3 {
        let mut client = connect(&server.addr).await;
        let stream = client
            .watch_weights(WatchWeightsRequest { after_version: 0 })
            .await
            .unwrap()
            .into_inner();
        watchers.push((client, stream));
    }
    for (_, stream) in &mut watchers {
        assert_eq!(next_weights(stream).await, (0, blob_v0.clone()));
    }
    let blob_v1: Vec<u8> = blob_v0.iter().map(|b| b.wrapping_add(1)).collect();
    server
        .client
        .publish_weights(tokio_stream::iter(weights_chunks(1, &blob_v1, 1 << 20)))
        .await
        .unwrap();
    for (_, stream) in &mut watchers {
        assert_eq!(next_weights(stream).await, (1, blob_v1.clone()));
    }
    // Versions must increase; a gap in the chunks is refused.
    let status = server
        .client
        .publish_weights(tokio_stream::iter(weights_chunks(1, &blob_v1, 1 << 20)))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let mut gappy = weights_chunks(2, &blob_v1, 1 << 20);
    gappy.remove(1);
    let status = server
        .client
        .publish_weights(tokio_stream::iter(gappy))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(status.message().contains("weights chunk 1: offset"), "{}", status.message());
    assert_eq!(stats(&mut server.client).await.weights_version, 1);
    // Shutdown ends the open watch streams instead of hanging.
    server.stop().await;
}

fn chunk(actor: u32, slots: &[u32], version: u64, steps: u32, sequence: u64) -> RolloutChunk {
    let n = steps as usize * slots.len();
    RolloutChunk {
        policy_version: version,
        actor_id: actor,
        env_slots: slots.to_vec(),
        num_steps: steps,
        env_id: ENV.into(),
        obs_spec: Some(ObsSpec {
            shape: vec![1],
            dtype: ObsDtype::U8 as i32,
        }),
        observations: vec![actor as u8; n].into(),
        actions: vec![0; n].into(),
        log_probs: vec![-1.0; n],
        values: vec![0.0; n],
        rewards: vec![0.0; n],
        dones: vec![false; n],
        truncated: vec![false; n],
        truncation_values: vec![0.0; n],
        level_seeds: vec![0; n],
        bootstrap_values: vec![0.0; slots.len()],
        sequence,
    }
}

#[tokio::test]
async fn sync_rollouts_are_exact_ordered_and_never_deadlock() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = start(dir.path(), ServerConfig::default()).await;
    let client = &mut server.client;
    // A stale chunk of version 0, then version-1 chunks arriving out of order.
    client.submit_rollouts(chunk(0, &[0, 1], 0, 4, 0)).await.unwrap();
    let waiter = {
        let mut learner = connect(&server.addr).await;
        tokio::spawn(async move {
            learner
                .next_rollout(NextRolloutRequest {
                    version: 1,
                    steps: 16,
                    timeout_ms: 60_000,
                })
                .await
                .unwrap()
                .into_inner()
        })
    };
    client.submit_rollouts(chunk(1, &[2, 3], 1, 4, 0)).await.unwrap();
    client.submit_rollouts(chunk(0, &[0, 1], 1, 4, 1)).await.unwrap();
    let batch = waiter.await.unwrap();
    assert!(!batch.timed_out);
    assert_eq!(batch.dropped_stale, 1);
    let order: Vec<(u32, u64)> = batch.chunks.iter().map(|c| (c.actor_id, c.policy_version)).collect();
    assert_eq!(order, [(0, 1), (1, 1)]);
    // A dead actor: only half the steps of version 2 ever come; the timeout returns them.
    client.submit_rollouts(chunk(1, &[2, 3], 2, 4, 1)).await.unwrap();
    let batch = client
        .next_rollout(NextRolloutRequest {
            version: 2,
            steps: 16,
            timeout_ms: 200,
        })
        .await
        .unwrap()
        .into_inner();
    assert!(batch.timed_out);
    assert_eq!(batch.chunks.len(), 1);
    // A bad chunk names the place.
    let mut bad = chunk(0, &[0, 1], 3, 2, 2);
    bad.rewards[3] = f32::INFINITY;
    let status = client.submit_rollouts(bad).await.unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(status.message().contains("step 1, env 1: reward inf"), "{}", status.message());
    server.stop().await;
}

#[tokio::test]
async fn async_rollouts_take_the_freshest_and_drop_the_stale() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::default();
    config.rollouts.mode = RolloutMode::Async;
    config.rollouts.max_policy_lag = 1;
    let mut server = start(dir.path(), config).await;
    let client = &mut server.client;
    for (version, sequence) in [(3, 0), (4, 1), (5, 2), (5, 3)] {
        client
            .submit_rollouts(chunk(0, &[0], version, 4, sequence))
            .await
            .unwrap();
    }
    let batch = client
        .next_rollout(NextRolloutRequest {
            version: 5,
            steps: 8,
            timeout_ms: 10_000,
        })
        .await
        .unwrap()
        .into_inner();
    // Version 3 is older than 5 - 1: dropped. Of 4, 5, 5 the two freshest are taken.
    assert_eq!(batch.dropped_stale, 1);
    let versions: Vec<u64> = batch.chunks.iter().map(|c| c.policy_version).collect();
    assert_eq!(versions, [5, 5]);
    assert_eq!(stats(client).await.rollout_chunks_queued, 1);
    server.stop().await;
}

#[tokio::test]
async fn restart_restores_table_counts_and_samples() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::default();
    config.demos.capacity = 8;
    let mut server = start(dir.path(), config.clone()).await;
    for level in 0..6u8 {
        server
            .client
            .submit_episodes(EpisodeBatch {
                episodes: vec![episode(u64::from(level), &[level, 1, level + 2], f32::from(level) / 10.0)],
            })
            .await
            .unwrap();
    }
    let before = stats(&mut server.client).await;
    let sample = |c: &mut BufferServerClient<Channel>| {
        let mut c = c.clone();
        async move {
            c.sample_demos(SampleDemosRequest { batch_size: 64, seed: 11 })
                .await
                .unwrap()
                .into_inner()
        }
    };
    let drawn = sample(&mut server.client).await;
    assert_eq!(drawn.obs_spec.as_ref().unwrap().shape, [1]);
    server.stop().await;
    let mut server = start(dir.path(), config).await;
    // The demos table and visit counts are durable (training progress is not).
    let after = stats(&mut server.client).await;
    let demos = |s: &StatsReply| {
        (s.demo_episodes, s.demo_rows, s.demo_levels, s.demo_mean_return, s.demo_mean_length, s.distinct_observations)
    };
    assert_eq!(demos(&after), demos(&before));
    assert_eq!(sample(&mut server.client).await, drawn);
    // The schema survived too: another env id is still refused.
    let mut other = episode(9, &[1], 1.0);
    other.env_id = "MiniGrid-Other-v0".into();
    let status = server
        .client
        .submit_episodes(EpisodeBatch { episodes: vec![other] })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    tokio::time::sleep(Duration::from_millis(1)).await;
    server.stop().await;
}
