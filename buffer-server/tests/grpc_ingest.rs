//! The gRPC write paths over a real socket (server in-process, tonic client): every
//! validation rule, all-or-nothing, 16 concurrent writers, auth, restart.

mod common;

use common::episode;
use common::server::{connect, start, stats};
use headstart_buffer_server::config::ServerConfig;
use headstart_proto::v1::buffer_server_client::BufferServerClient;
use headstart_proto::v1::{
    Episode, EpisodeBatch, ObsDtype, RolloutChunk, SampleDemosRequest, StatsReply,
};
use tonic::Code;
use tonic::transport::Channel;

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
    cases.push((
        "action range",
        e,
        "episode 1, step 1: action 9 out of range 0..7",
    ));
    let mut e = good.clone();
    e.rewards[2] = f32::NAN;
    cases.push((
        "finite rewards",
        e,
        "episode 1, step 2: reward NaN is not finite",
    ));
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
    cases.push((
        "default message",
        Episode::default(),
        "episode 1: env_id is empty",
    ));
    let long: Vec<u8> = vec![1; 11];
    cases.push((
        "size limit",
        episode(1, &long, 1.0),
        "episode 1: 11 steps, more than the limit of 10",
    ));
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
        assert!(
            status.message().contains(message),
            "{rule}: {:?}",
            status.message()
        );
        let status = client
            .submit_demos(tokio_stream::iter(batch))
            .await
            .unwrap_err();
        assert_eq!(
            status.code(),
            Code::InvalidArgument,
            "{rule} (demos): {status:?}"
        );
        assert!(
            status.message().contains(message),
            "{rule} (demos): {:?}",
            status.message()
        );
        assert_eq!(stats(client).await, before, "{rule} changed the table");
    }
    // Empty calls.
    let status = client
        .submit_episodes(EpisodeBatch::default())
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let status = client
        .submit_demos(tokio_stream::iter(Vec::<Episode>::new()))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let status = client
        .submit_rollouts(RolloutChunk::default())
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let status = client
        .sample_demos(SampleDemosRequest {
            batch_size: 0,
            ..Default::default()
        })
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
                    client
                        .submit_demos(tokio_stream::iter(vec![demo]))
                        .await
                        .unwrap();
                } else {
                    client
                        .submit_episodes(EpisodeBatch {
                            episodes: vec![demo],
                        })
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
    let mut server = start(
        dir.path(),
        ServerConfig {
            demos: after_config(),
            ..ServerConfig::default()
        },
    )
    .await;
    assert_eq!(stats(&mut server.client).await.demo_rows, rows);
    server.stop().await;
}

fn after_config() -> headstart_buffer_server::config::DemosConfig {
    headstart_buffer_server::config::DemosConfig {
        capacity: 1_000_000,
        ..Default::default()
    }
}

/// Every RPC but Stats, called on a server with a token, with the given `authorization`
/// (None: no header): the status code of each.
async fn codes_of_every_guarded_call(
    client: &mut BufferServerClient<Channel>,
    authorization: Option<&str>,
) -> Vec<(&'static str, Code)> {
    use headstart_proto::v1::{
        EvaluationReport, ExportDemosRequest, Heartbeat, NextRolloutRequest, SnapshotRequest,
        WatchWeightsRequest, WeightsChunk,
    };
    fn with<T>(message: T, authorization: Option<&str>) -> tonic::Request<T> {
        let mut request = tonic::Request::new(message);
        if let Some(value) = authorization {
            request
                .metadata_mut()
                .insert("authorization", value.parse().unwrap());
        }
        request
    }
    fn code<T>(result: Result<T, tonic::Status>) -> Code {
        match result {
            Ok(_) => Code::Ok,
            Err(status) => status.code(),
        }
    }
    let a = authorization;
    let batch = EpisodeBatch {
        episodes: vec![episode(0, &[1], 1.0)],
    };
    let chunk = WeightsChunk {
        version: 1,
        total_len: 1,
        data: vec![0u8].into(),
        ..Default::default()
    };
    vec![
        (
            "SubmitEpisodes",
            code(client.submit_episodes(with(batch, a)).await),
        ),
        (
            "SubmitRollouts",
            code(
                client
                    .submit_rollouts(with(RolloutChunk::default(), a))
                    .await,
            ),
        ),
        (
            "NextRollout",
            code(
                client
                    .next_rollout(with(
                        NextRolloutRequest {
                            version: 0,
                            steps: 1,
                            timeout_ms: 1,
                            require_full: false,
                        },
                        a,
                    ))
                    .await,
            ),
        ),
        (
            "SubmitDemos",
            code(
                client
                    .submit_demos(with(tokio_stream::iter(vec![episode(0, &[1], 1.0)]), a))
                    .await,
            ),
        ),
        (
            "SampleDemos",
            code(
                client
                    .sample_demos(with(
                        SampleDemosRequest {
                            batch_size: 1,
                            ..Default::default()
                        },
                        a,
                    ))
                    .await,
            ),
        ),
        (
            "PublishWeights",
            code(
                client
                    .publish_weights(with(tokio_stream::iter(vec![chunk]), a))
                    .await,
            ),
        ),
        (
            "WatchWeights",
            code(
                client
                    .watch_weights(with(WatchWeightsRequest::default(), a))
                    .await,
            ),
        ),
        (
            "Snapshot",
            code(client.snapshot(with(SnapshotRequest::default(), a)).await),
        ),
        (
            "ExportDemos",
            code(
                client
                    .export_demos(with(ExportDemosRequest::default(), a))
                    .await,
            ),
        ),
        (
            "Heartbeat",
            code(
                client
                    .heartbeat(with(
                        Heartbeat {
                            actor_id: 7,
                            frames: 100,
                            ..Default::default()
                        },
                        a,
                    ))
                    .await,
            ),
        ),
        (
            "ReportEvaluation",
            code(
                client
                    .report_evaluation(with(EvaluationReport::default(), a))
                    .await,
            ),
        ),
    ]
}

/// With a token, every RPC but Stats is UNAUTHENTICATED without it or with a wrong one
/// (compared in constant time) and changes nothing; with it, the calls go through.
#[tokio::test]
async fn every_call_but_stats_needs_the_token() {
    let dir = tempfile::tempdir().unwrap();
    let config = ServerConfig {
        auth_token: Some("s3cret".into()),
        ..ServerConfig::default()
    };
    let mut server = start(dir.path(), config).await;
    let state = |s: &StatsReply| {
        (
            s.demo_episodes,
            s.demo_rows,
            s.weights_version,
            s.weights_served,
            s.actors_alive,
            s.frames,
            s.rollout_chunks_queued,
        )
    };
    let before = state(&stats(&mut server.client).await);
    for authorization in [
        None,
        Some("Bearer wrong"),
        Some("Bearer s3cre"),
        Some("s3cret"),
    ] {
        let codes = codes_of_every_guarded_call(&mut server.client, authorization).await;
        assert_eq!(codes.len(), 11, "every RPC of the service but Stats");
        for (rpc, code) in codes {
            assert_eq!(code, Code::Unauthenticated, "{rpc} with {authorization:?}");
        }
        assert_eq!(
            state(&stats(&mut server.client).await),
            before,
            "{authorization:?}"
        );
    }
    // With the token the same calls pass the check: the writes change the state, and
    // whatever fails now fails for another reason than the token.
    let codes = codes_of_every_guarded_call(&mut server.client, Some("Bearer s3cret")).await;
    for (rpc, code) in &codes {
        assert_ne!(*code, Code::Unauthenticated, "{rpc} with the token");
    }
    let after = stats(&mut server.client).await;
    assert_eq!(
        after.demo_episodes, 2,
        "SubmitEpisodes and SubmitDemos went through"
    );
    assert_eq!(after.actors_alive, 1, "the heartbeat went through");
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
                episodes: vec![episode(
                    u64::from(level),
                    &[level, 1, level + 2],
                    f32::from(level) / 10.0,
                )],
            })
            .await
            .unwrap();
    }
    let before = stats(&mut server.client).await;
    let sample = |c: &mut BufferServerClient<Channel>| {
        let mut c = c.clone();
        async move {
            c.sample_demos(SampleDemosRequest {
                batch_size: 64,
                seed: 11,
                ..Default::default()
            })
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
        (
            s.demo_episodes,
            s.demo_rows,
            s.demo_levels,
            s.demo_mean_return,
            s.demo_mean_length,
            s.distinct_observations,
        )
    };
    assert_eq!(demos(&after), demos(&before));
    assert_eq!(sample(&mut server.client).await, drawn);
    // Several seeds in one call: the same rows as one call per seed, in order.
    let draw = |seed: Option<u64>, seeds: Vec<u64>| {
        let mut c = server.client.clone();
        async move {
            c.sample_demos(SampleDemosRequest {
                batch_size: 64,
                seed: seed.unwrap_or(0),
                seeds,
            })
            .await
            .map(|r| r.into_inner())
        }
    };
    let both = draw(None, vec![11, 12]).await.unwrap();
    let second = draw(Some(12), vec![]).await.unwrap();
    assert_eq!(
        both.observations,
        [drawn.observations.clone(), second.observations].concat()
    );
    assert_eq!(
        both.actions,
        [drawn.actions.clone(), second.actions].concat()
    );
    let other_seed = draw(Some(13), vec![]).await.unwrap();
    assert_ne!(drawn.observations, other_seed.observations);
    let too_many = draw(None, vec![0; 1 << 15]).await.unwrap_err();
    assert_eq!(too_many.code(), Code::InvalidArgument);
    assert!(
        too_many.message().starts_with("seeds: 32768 draws"),
        "{too_many:?}"
    );
    // The schema survived too: another env id is still refused.
    let mut other = episode(9, &[1], 1.0);
    other.env_id = "MiniGrid-Other-v0".into();
    let status = server
        .client
        .submit_episodes(EpisodeBatch {
            episodes: vec![other],
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    server.stop().await;
}

/// MiniGrid views are checked byte by byte against the encoding: an episode of all-255
/// bytes, or one impossible cell in a real-looking view, is refused naming the episode, step
/// and cell, and nothing is applied; a well-formed view is accepted.
#[tokio::test]
async fn minigrid_views_that_the_encoding_cannot_produce_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = start(dir.path(), ServerConfig::default()).await;
    // A view: unseen cells, empty floor, a grey wall row and a purple locked door.
    let mut view = vec![0u8; 7 * 7 * 3];
    for cell in 0..49 {
        let code: [u8; 3] = match cell {
            0..=6 => [2, 5, 0],
            7..=20 => [1, 0, 0],
            24 => [4, 3, 2],
            25 => [5, 2, 0],
            _ => [0, 0, 0],
        };
        view[cell * 3..cell * 3 + 3].copy_from_slice(&code);
    }
    let minigrid = |views: Vec<Vec<u8>>| {
        let steps = views.len();
        Episode {
            env_id: "MiniGrid-ObstructedMaze-1Dlhb-v0".into(),
            level_seed: 3,
            obs_spec: Some(headstart_proto::v1::ObsSpec {
                shape: vec![7, 7, 3],
                dtype: ObsDtype::U8 as i32,
            }),
            observations: views.concat().into(),
            actions: vec![2u8; steps].into(),
            rewards: vec![0.0; steps],
            terminated: true,
            ..Episode::default()
        }
    };
    let poisoned = |cell: usize, code: [u8; 3]| {
        let mut bad = view.clone();
        bad[cell * 3..cell * 3 + 3].copy_from_slice(&code);
        minigrid(vec![view.clone(), bad])
    };
    let cases = [
        (minigrid(vec![vec![255; 147]]), "step 0, view cell (0, 0)"),
        (poisoned(30, [10, 0, 0]), "object 10"),
        (poisoned(30, [1, 2, 0]), "an empty cell is (1, 0, 0)"),
        (poisoned(24, [4, 3, 3]), "a door's state"),
        (poisoned(25, [5, 2, 1]), "only doors have a state"),
        (poisoned(3, [2, 6, 0]), "colour 6"),
    ];
    for (episode, wanted) in cases {
        let status = server
            .client
            .submit_demos(tokio_stream::iter(vec![
                minigrid(vec![view.clone()]),
                episode,
            ]))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{wanted}");
        assert!(
            status.message().starts_with("episode 1, step"),
            "{}",
            status.message()
        );
        assert!(
            status.message().contains(wanted),
            "{wanted}: {}",
            status.message()
        );
        assert_eq!(stats(&mut server.client).await.demo_episodes, 0, "{wanted}");
    }
    let cell = server
        .client
        .submit_demos(tokio_stream::iter(vec![poisoned(30, [10, 0, 0])]))
        .await
        .unwrap_err();
    assert!(
        cell.message().contains("step 1, view cell (4, 2)"),
        "{}",
        cell.message()
    );
    server
        .client
        .submit_demos(tokio_stream::iter(vec![minigrid(vec![view.clone(), view])]))
        .await
        .unwrap();
    assert_eq!(stats(&mut server.client).await.demo_episodes, 1);
    server.stop().await;
}
