//! Startup and shutdown, mini-redis style: one service, one CancellationToken that the
//! gRPC server, the long-lived WatchWeights streams, the shm uplink and the snapshot timer
//! all watch. Shutdown writes a final snapshot.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use headstart_proto::v1::buffer_server_server::BufferServerServer;
use headstart_proto::{FILE_DESCRIPTOR_SET, MAX_MESSAGE_BYTES};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Identity, ServerTlsConfig};

use crate::config::ServerConfig;
use crate::persist::PersistError;
use crate::service::{BufferService, Shared};
use crate::store::{DemoStore, Recovery};
use crate::validate::Validator;

/// What [`prepare`] needs (the listener goes to [`serve`]).
#[derive(Debug, Clone)]
pub struct ServerOptions {
    pub data_dir: PathBuf,
    pub config: ServerConfig,
    /// Bind `shm://NAME` for the bulk uplink.
    pub shm: Option<String>,
    /// Replays every offline demonstration before it is accepted (None: not replayed).
    pub verifier: Option<std::sync::Arc<dyn crate::verify::DemoVerifier>>,
    /// Serve TLS only, with this identity (None: plain text).
    pub tls: Option<ServerTls>,
}

/// The server's TLS identity (PEM), and the CA whose certificates clients must present
/// (mutual TLS) when one is given. It covers every service on the port: the buffer
/// server's, health and reflection.
#[derive(Clone, PartialEq, Eq)]
pub struct ServerTls {
    pub cert_pem: Vec<u8>,
    pub key_pem: Vec<u8>,
    pub client_ca_pem: Option<Vec<u8>>,
}

/// Never the key: options get logged.
impl std::fmt::Debug for ServerTls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServerTls")
            .field("cert_pem_bytes", &self.cert_pem.len())
            .field("mutual", &self.client_ca_pem.is_some())
            .finish_non_exhaustive()
    }
}

impl ServerTls {
    /// tonic's config, checked now (a key that does not match its certificate, a file that
    /// does not parse) rather than when the first client connects.
    fn config(&self) -> Result<ServerTlsConfig, ServerError> {
        let mut config =
            ServerTlsConfig::new().identity(Identity::from_pem(&self.cert_pem, &self.key_pem));
        if let Some(ca) = &self.client_ca_pem {
            config = config.client_ca_root(Certificate::from_pem(ca));
        }
        tonic::transport::Server::builder()
            .tls_config(config.clone())
            .map_err(|e| ServerError::Tls(causes(&e)))?;
        Ok(config)
    }
}

/// `error` and its causes, `: `-separated (tonic's own message is only "transport error").
fn causes(error: &(dyn std::error::Error + 'static)) -> String {
    let mut parts = vec![error.to_string()];
    let mut next = error.source();
    while let Some(cause) = next {
        parts.push(cause.to_string());
        next = cause.source();
    }
    parts.join(": ")
}

#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error(transparent)]
    Persist(#[from] PersistError),
    #[error("shm uplink: {0}")]
    Shm(#[from] headstart_transport::TransportError),
    #[error("gRPC server: {0}")]
    Transport(#[from] tonic::transport::Error),
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    #[error("TLS identity (--tls-cert, --tls-key, --tls-client-ca): {0}")]
    Tls(String),
    #[error("startup task failed: {0}")]
    Join(#[from] tokio::task::JoinError),
}

/// A server that has restored its state and is ready to serve.
pub struct Ready {
    pub shared: Arc<Shared>,
    pub recovery: Recovery,
    shm: Option<headstart_transport::AnySubscriber>,
    tls: Option<ServerTlsConfig>,
}

/// Opens the data directory (snapshot + log replay) and binds the shm uplink.
pub async fn prepare(
    options: &ServerOptions,
    shutdown: CancellationToken,
) -> Result<Ready, ServerError> {
    let tls = options.tls.as_ref().map(ServerTls::config).transpose()?;
    let dir = options.data_dir.clone();
    let config = options.config.clone();
    let (store, recovery) = tokio::task::spawn_blocking(move || {
        let (store, recovery) = DemoStore::open(
            &dir,
            config.demos.clone(),
            Validator::new(config.validation.clone()),
        )?;
        // A restart compacts what it replayed at once: a server that keeps crashing before
        // its periodic snapshot is due never lets the log grow past one interval's records.
        if recovery.replayed_records > 0 {
            store.snapshot()?;
        }
        Ok::<_, crate::persist::PersistError>((store, recovery))
    })
    .await??;
    let shared = Arc::new(
        Shared::new(options.config.clone(), store, shutdown)
            .with_verifier(options.verifier.clone()),
    );
    let shm = match &options.shm {
        Some(name) => Some(crate::shm::bind(name).await?),
        None => None,
    };
    Ok(Ready {
        shared,
        recovery,
        shm,
        tls,
    })
}

/// Serves on `listener` until `shutdown` is cancelled, then writes a final snapshot.
pub async fn serve(ready: Ready, listener: TcpListener) -> Result<(), ServerError> {
    let Ready {
        shared, shm, tls, ..
    } = ready;
    let shutdown = shared.shutdown.clone();
    let mut tasks = tokio::task::JoinSet::new();
    if let Some(subscriber) = shm {
        tasks.spawn(crate::shm::ingest(
            subscriber,
            Arc::clone(&shared),
            shutdown.clone(),
        ));
    }
    if shared.config.snapshot_interval_s > 0 {
        let every = Duration::from_secs(shared.config.snapshot_interval_s);
        tasks.spawn(periodic_snapshots(
            Arc::clone(&shared),
            every,
            shutdown.clone(),
        ));
    }

    let (reporter, health) = tonic_health::server::health_reporter();
    reporter
        .set_serving::<BufferServerServer<BufferService>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let service = BufferServerServer::new(BufferService::new(Arc::clone(&shared)))
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let service = InterceptedService::new(
        service,
        crate::auth::interceptor(shared.config.auth_token.clone()),
    );
    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = tls {
        builder = builder.tls_config(tls)?;
    }
    let served = builder
        .add_service(health)
        .add_service(reflection)
        .add_service(service)
        .serve_with_incoming_shutdown(
            headstart_transport::grpc::incoming(listener),
            shutdown.clone().cancelled_owned(),
        )
        .await;
    shutdown.cancel();
    while tasks.join_next().await.is_some() {}
    let final_snapshot = {
        let shared = Arc::clone(&shared);
        tokio::task::spawn_blocking(move || shared.store.snapshot()).await?
    };
    served?;
    let (path, bytes) = final_snapshot?;
    tracing::info!(path = %path.display(), bytes, "final snapshot written");
    Ok(())
}

async fn periodic_snapshots(shared: Arc<Shared>, every: Duration, shutdown: CancellationToken) {
    let mut ticks = tokio::time::interval(every);
    ticks.tick().await;
    loop {
        tokio::select! {
            _ = ticks.tick() => {}
            _ = shutdown.cancelled() => return,
        }
        let shared = Arc::clone(&shared);
        let result = tokio::task::spawn_blocking(move || {
            shared
                .store
                .dirty()
                .then(|| shared.store.snapshot())
                .transpose()
        })
        .await;
        match result {
            Ok(Ok(_)) => {}
            Ok(Err(error)) => tracing::error!(%error, "periodic snapshot failed"),
            Err(error) => tracing::error!(%error, "periodic snapshot task failed"),
        }
    }
}

/// Serves Prometheus metrics on `addr` (`/metrics`); call inside a tokio runtime.
pub fn install_metrics(addr: SocketAddr) -> Result<(), metrics_exporter_prometheus::BuildError> {
    metrics_exporter_prometheus::PrometheusBuilder::new()
        .with_http_listener(addr)
        .install()
}
