//! The learner's buffer server connection: every call that fails because the server went
//! away (or restarted) reconnects with backoff and is made again.

use std::future::Future;
use std::time::Duration;

use headstart_proto::client::{Backoff, Client, ClientError, ClientOptions, connect, retryable};
use headstart_proto::v1::{StatsReply, StatsRequest};
use tokio_util::sync::CancellationToken;
use tonic::Status;

use super::error::ServiceError;

pub struct Link {
    server: String,
    options: ClientOptions,
    shutdown: CancellationToken,
    pub client: Client,
}

impl Link {
    /// Connects, retrying while the server is not up; None on shutdown.
    pub async fn connect(
        server: &str,
        options: &ClientOptions,
        shutdown: &CancellationToken,
    ) -> Result<Option<Link>, ServiceError> {
        let backoff = Backoff::default();
        let mut delay = backoff.initial;
        loop {
            match connect(server, options).await {
                Ok(client) => {
                    return Ok(Some(Link {
                        server: server.to_owned(),
                        options: options.clone(),
                        shutdown: shutdown.clone(),
                        client,
                    }));
                }
                Err(error @ ClientError::Connect { .. }) => {
                    tracing::warn!(%error, retry_in_ms = delay.as_millis() as u64, "buffer server unreachable");
                }
                Err(error) => return Err(ServiceError::Client(error)),
            }
            tokio::select! {
                _ = tokio::time::sleep(delay) => {}
                _ = shutdown.cancelled() => return Ok(None),
            }
            delay = backoff.next(delay);
        }
    }

    /// Makes `rpc` until it succeeds or the server refuses it; None on shutdown while the
    /// server is away.
    pub async fn call<T, Fut>(
        &mut self,
        what: &'static str,
        mut rpc: impl FnMut(Client) -> Fut,
    ) -> Result<Option<T>, ServiceError>
    where
        Fut: Future<Output = Result<tonic::Response<T>, Status>>,
    {
        loop {
            match self.once(what, &mut rpc).await? {
                Some(reply) => return Ok(Some(reply)),
                None if self.reconnect().await? => {}
                None => return Ok(None),
            }
        }
    }

    /// Makes `rpc` once: its reply, or None when the server was lost (the caller reconnects).
    pub async fn once<T, Fut>(
        &mut self,
        what: &'static str,
        rpc: &mut impl FnMut(Client) -> Fut,
    ) -> Result<Option<T>, ServiceError>
    where
        Fut: Future<Output = Result<tonic::Response<T>, Status>>,
    {
        match rpc(self.client.clone()).await {
            Ok(reply) => Ok(Some(reply.into_inner())),
            Err(status) if retryable(&status) => {
                tracing::warn!(%status, call = what, "buffer server lost");
                Ok(None)
            }
            Err(status) => Err(ServiceError::Rejected { call: what, status }),
        }
    }

    /// A fresh connection after a lost call (the channel would reconnect by itself, but a
    /// fresh one also drops a broken HTTP/2 session); false on shutdown.
    pub async fn reconnect(&mut self) -> Result<bool, ServiceError> {
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
            _ = self.shutdown.cancelled() => return Ok(false),
        }
        match Link::connect(&self.server, &self.options, &self.shutdown).await? {
            Some(fresh) => {
                self.client = fresh.client;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    pub async fn stats(&mut self) -> Result<Option<StatsReply>, ServiceError> {
        self.call(
            "Stats",
            |mut c| async move { c.stats(StatsRequest {}).await },
        )
        .await
    }
}
