//! The streaming tables over a real socket: weights publish + watch, rollouts in sync and
//! async mode, health and reflection.

mod common;

use common::server::{connect, start, stats};
use common::{ENV, episode};
use headstart_buffer_server::config::{ServerConfig, SyncMode};
use headstart_proto::v1::{
    Episode, EpisodeBatch, EpisodeSource, ModelSpec, NextRolloutRequest, ObsDtype, ObsSpec,
    RolloutChunk, WatchWeightsRequest, WeightsChunk,
};
use tonic::Code;
use tonic::transport::Channel;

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

async fn next_weights(stream: &mut tonic::Streaming<WeightsChunk>) -> (u64, Vec<u8>) {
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
    let blob_v0: Vec<u8> = (0..2_500_000u32).map(|i| (i % 251) as u8).collect();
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
            .watch_weights(WatchWeightsRequest {
                after_version: 0,
                ..Default::default()
            })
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
    // The served version resent unchanged is a no-op (a resumed learner republishes it);
    // the same version with other bytes, an older one, or a gap in the chunks is refused.
    let resent = server
        .client
        .publish_weights(tokio_stream::iter(weights_chunks(1, &blob_v1, 1 << 20)))
        .await
        .unwrap();
    assert_eq!(resent.into_inner().version, 1);
    for (version, blob) in [(1, &blob_v0), (0, &blob_v0)] {
        let status = server
            .client
            .publish_weights(tokio_stream::iter(weights_chunks(version, blob, 1 << 20)))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "version {version}");
    }
    let mut gappy = weights_chunks(2, &blob_v1, 1 << 20);
    gappy.remove(1);
    let status = server
        .client
        .publish_weights(tokio_stream::iter(gappy))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(
        status
            .message()
            .contains("weights chunk 1 (version 2): offset"),
        "{}",
        status.message()
    );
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
    client
        .submit_rollouts(chunk(0, &[0, 1], 0, 4, 0))
        .await
        .unwrap();
    let waiter = {
        let mut learner = connect(&server.addr).await;
        tokio::spawn(async move {
            learner
                .next_rollout(NextRolloutRequest {
                    version: 1,
                    steps: 16,
                    timeout_ms: 60_000,
                    require_full: false,
                })
                .await
                .unwrap()
                .into_inner()
        })
    };
    client
        .submit_rollouts(chunk(1, &[2, 3], 1, 4, 0))
        .await
        .unwrap();
    client
        .submit_rollouts(chunk(0, &[0, 1], 1, 4, 1))
        .await
        .unwrap();
    let batch = waiter.await.unwrap();
    assert!(!batch.timed_out);
    assert_eq!(batch.dropped_stale, 1);
    let order: Vec<(u32, u64)> = batch
        .chunks
        .iter()
        .map(|c| (c.actor_id, c.policy_version))
        .collect();
    assert_eq!(order, [(0, 1), (1, 1)]);
    // A dead actor: only half the steps of version 2 ever come; the timeout returns them.
    client
        .submit_rollouts(chunk(1, &[2, 3], 2, 4, 1))
        .await
        .unwrap();
    let batch = client
        .next_rollout(NextRolloutRequest {
            version: 2,
            steps: 16,
            timeout_ms: 200,
            require_full: false,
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
    assert!(
        status.message().contains("step 1, env 1: reward inf"),
        "{}",
        status.message()
    );
    server.stop().await;
}

#[tokio::test]
async fn async_rollouts_take_the_freshest_and_drop_the_stale() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::default();
    config.rollouts.mode = SyncMode::Async;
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
            require_full: false,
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
async fn health_and_reflection_are_served() {
    use tonic_health::pb::HealthCheckRequest;
    use tonic_health::pb::health_client::HealthClient;
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;

    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), ServerConfig::default()).await;
    let channel = Channel::from_shared(server.addr.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let reply = HealthClient::new(channel.clone())
        .check(HealthCheckRequest {
            service: "headstart.v1.BufferServer".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        reply.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut responses = ServerReflectionClient::new(channel)
        .server_reflection_info(tokio_stream::iter(vec![request]))
        .await
        .unwrap()
        .into_inner();
    let Some(MessageResponse::ListServicesResponse(list)) =
        responses.message().await.unwrap().unwrap().message_response
    else {
        panic!("no service list");
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    assert!(
        names.contains(&"headstart.v1.BufferServer".to_owned()),
        "{names:?}"
    );
    server.stop().await;
}

/// Sync mode: the window of recent online returns (`return_mean100`) is filled at each
/// version's commit, in the commit's canonical order, so it does not depend on which actor's
/// episodes arrived first, also once more than 100 returns have passed through it (in
/// arrival order the last 100 of these 160 are a different set for each order).
#[tokio::test]
async fn sync_mode_return_window_does_not_depend_on_arrival_order() {
    let batch = |actor: u32| EpisodeBatch {
        episodes: (0..80u32)
            .map(|i| Episode {
                policy_version: 1,
                actor_id: actor,
                source: EpisodeSource::Online as i32,
                ..episode(
                    u64::from(actor * 1000 + i),
                    &[i as u8, actor as u8],
                    (actor * 80 + i) as f32 / 160.0,
                )
            })
            .collect(),
    };
    let mut means = Vec::new();
    for first in [0u32, 1] {
        let dir = tempfile::tempdir().unwrap();
        let mut config = ServerConfig::default();
        config.rollouts.mode = SyncMode::Sync;
        let mut server = start(dir.path(), config).await;
        let client = &mut server.client;
        client
            .publish_weights(tokio_stream::iter(weights_chunks(1, &[7; 64], 64)))
            .await
            .unwrap();
        for actor in [first, 1 - first] {
            client.submit_episodes(batch(actor)).await.unwrap();
        }
        let staged = stats(client).await;
        assert_eq!(
            (staged.return_mean100, staged.episodes_in_window),
            (None, 0),
            "staged episodes count at their commit"
        );
        // The learner takes version 1's batch (none came: it times out), which commits.
        client
            .next_rollout(NextRolloutRequest {
                version: 1,
                steps: 1,
                timeout_ms: 50,
                require_full: false,
            })
            .await
            .unwrap();
        let after = stats(client).await;
        assert_eq!(after.demo_episodes, 160);
        assert_eq!((after.episodes_in_window, after.episodes_total), (100, 160));
        means.push(after.return_mean100.expect("a full window"));
        server.stop().await;
    }
    assert!(means[0] > 0.0, "{means:?}");
    assert_eq!(means[0], means[1], "return_mean100 by arrival order");
}
