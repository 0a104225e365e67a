//! An in-process buffer server on a real loopback socket, and a tonic client for it.

use std::path::Path;

use headstart_buffer_server::config::ServerConfig;
use headstart_buffer_server::server::{self, ServerOptions};
use headstart_proto::MAX_MESSAGE_BYTES;
use headstart_proto::v1::buffer_server_client::BufferServerClient;
use headstart_proto::v1::{StatsReply, StatsRequest};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use tonic::transport::Channel;

pub struct Running {
    pub client: BufferServerClient<Channel>,
    pub addr: String,
    shutdown: CancellationToken,
    task: JoinHandle<()>,
}

impl Running {
    pub async fn stop(self) {
        self.shutdown.cancel();
        self.task.await.unwrap();
    }
}

pub async fn start(dir: &Path, config: ServerConfig) -> Running {
    let shutdown = CancellationToken::new();
    let options = ServerOptions {
        data_dir: dir.to_owned(),
        config,
        shm: None,
        verifier: None,
        tls: None,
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

pub async fn connect(addr: &str) -> BufferServerClient<Channel> {
    BufferServerClient::connect(addr.to_owned())
        .await
        .unwrap()
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES)
}

pub async fn stats(client: &mut BufferServerClient<Channel>) -> StatsReply {
    client.stats(StatsRequest {}).await.unwrap().into_inner()
}
