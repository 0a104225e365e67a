//! Publishing the learner's weights: the safetensors bytes of a version, their sha256 (the
//! `weights_sha256` of metrics rows), and the PublishWeights stream of their chunks.

use bytes::Bytes;
use headstart_policy::ModelSpec;
use headstart_proto::v1::Weights;
use headstart_proto::weights::to_chunks;
use sha2::Digest;

use super::error::ServiceError;
use super::link::Link;
use crate::Learner;

/// The learner's weights as one version, ready to publish.
pub struct Blob {
    weights: Weights,
    pub sha256: String,
}

impl Blob {
    /// The weights as `version` (their header names it; after a resume or a lost server it
    /// is above the learner's update count, see the service's module doc).
    pub fn of(learner: &Learner, version: u64) -> Result<Blob, ServiceError> {
        let spec = &learner.config().spec;
        let bytes = Bytes::from(
            headstart_policy::encode_weights(spec, version, &learner.params().tensor_map())
                .map_err(crate::LearnerError::from)?,
        );
        let sha256 = hex::encode(sha2::Sha256::digest(&bytes));
        let weights = Weights {
            version,
            model_spec: Some(headstart_proto::v1::ModelSpec {
                architecture: match spec {
                    ModelSpec::MinigridMlp { .. } => "minigrid-mlp".into(),
                    ModelSpec::Impala { .. } => "impala".into(),
                },
                num_actions: spec.num_actions() as u32,
                ..Default::default()
            }),
            safetensors: bytes,
        };
        Ok(Blob { weights, sha256 })
    }
}

/// Publishes the current weights as `version`; returns (served version, sha256 of the
/// safetensors bytes), None on shutdown while the server is away.
pub async fn publish(
    link: &mut Link,
    learner: &Learner,
    version: u64,
) -> Result<Option<(u64, String)>, ServiceError> {
    publish_blob(link, Blob::of(learner, version)?).await
}

pub async fn publish_blob(
    link: &mut Link,
    Blob { weights, sha256 }: Blob,
) -> Result<Option<(u64, String)>, ServiceError> {
    let chunks = to_chunks(&weights);
    let ack = link
        .call("PublishWeights", |mut c| {
            let chunks = chunks.clone();
            async move { c.publish_weights(tokio_stream::iter(chunks)).await }
        })
        .await?;
    Ok(ack.map(|ack| (ack.version, sha256)))
}
