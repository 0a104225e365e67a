//! The roles as real processes for the actor and learner tests: a buffer server and actors
//! (`headstart buffer-server`, `headstart actor`), killed when dropped, and the test's own
//! stand-in for the learner over gRPC (publish weights, take `NextRollout(v)`).

use std::path::Path;

use candle_core::Device;
use headstart_policy::{ModelSpec, Params, encode_weights};
use headstart_proto::MAX_MESSAGE_BYTES;
use headstart_proto::v1::buffer_server_client::BufferServerClient;
use headstart_proto::v1::{
    NextRolloutRequest, RolloutBatch, StatsReply, StatsRequest, WeightsChunk,
};
use headstart_transport::probe::PeerProcess;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde_json::Value;
use tonic::transport::Channel;

use super::EXE;

pub const TASK: &str = "MiniGrid-Empty-5x5-v0";
pub const ENVS: usize = 2;
pub const STEPS: usize = 16;
pub const SEED: u64 = 3;

/// A child process killed (SIGKILL) when dropped, so a failing test leaves nothing behind.
pub struct Proc(pub PeerProcess);

impl Proc {
    pub fn spawn(args: &[&str]) -> Proc {
        Proc(PeerProcess::spawn(Path::new(EXE), args).unwrap())
    }

    pub fn event(&mut self, event: &str) -> Value {
        self.0.next_event(event).unwrap()
    }

    pub fn kill(&mut self) {
        let _ = self.0.child.kill();
        let _ = self.0.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Starts a buffer server on `listen` and returns it with its `grpc://` address.
pub fn server(dir: &Path, listen: &str) -> (Proc, String) {
    server_with(dir, listen, &[])
}

/// [`server`] with extra arguments (`--shm NAME`).
pub fn server_with(dir: &Path, listen: &str, extra: &[&str]) -> (Proc, String) {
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

pub fn actor(grpc: &str, actor_id: u32, extra: &[&str]) -> Proc {
    actor_with_steps(grpc, actor_id, STEPS, extra)
}

pub fn actor_with_steps(grpc: &str, actor_id: u32, steps: usize, extra: &[&str]) -> Proc {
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
pub struct Learner {
    runtime: tokio::runtime::Runtime,
    client: BufferServerClient<Channel>,
    spec: ModelSpec,
    params: Params,
}

impl Learner {
    pub fn connect(grpc: &str) -> Learner {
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

    pub fn weights(&self, version: u64) -> Vec<u8> {
        encode_weights(&self.spec, version, &self.params.tensor_map()).unwrap()
    }

    /// Publishes `version` in 64 KiB chunks.
    pub fn publish(&mut self, version: u64) {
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

    pub fn next_rollout(&mut self, version: u64, steps: usize) -> RolloutBatch {
        let request = NextRolloutRequest {
            version,
            steps: steps as u32,
            timeout_ms: 120_000,
            require_full: false,
        };
        self.runtime
            .block_on(self.client.next_rollout(request))
            .unwrap()
            .into_inner()
    }

    pub fn stats(&mut self) -> StatsReply {
        self.runtime
            .block_on(self.client.stats(StatsRequest {}))
            .unwrap()
            .into_inner()
    }
}

/// (actor, slots, num_steps, version, sequence) of every chunk.
pub fn layout(batch: &RolloutBatch) -> Vec<(u32, Vec<u32>, u32, u64, u64)> {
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

/// The `HOST:PORT` of a `grpc://` address, to start a server again where one was.
pub fn listen_address(grpc: &str) -> String {
    grpc.trim_start_matches("grpc://").to_owned()
}

/// `headstart ROLE --server grpc://127.0.0.1:1 CASE...` exits with code 2 (bad input, before
/// any connection) for every case.
pub fn bad_arguments_exit_with_code_2(role: &str, cases: &[&[&str]]) {
    for case in cases {
        let mut full = vec![role, "--server", "grpc://127.0.0.1:1"];
        full.extend_from_slice(case);
        let out = std::process::Command::new(EXE)
            .args(&full)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{full:?}: {out:?}");
    }
}
