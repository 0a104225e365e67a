//! The weights table: the latest policy the learner published, broadcast to every actor.

use std::sync::Arc;

use headstart_proto::v1::{Weights, WeightsChunk};
use headstart_proto::weights::Reassembler;
use tokio::sync::watch;

use crate::validate::ValidationError;

#[derive(Debug)]
pub struct WeightsTable {
    latest: watch::Sender<Option<Arc<Weights>>>,
}

impl Default for WeightsTable {
    fn default() -> Self {
        Self {
            latest: watch::Sender::new(None),
        }
    }
}

impl WeightsTable {
    /// Serves `weights` from now on; versions must increase. Publishing the served version
    /// again with the same bytes is accepted and changes nothing: a learner that lost the
    /// reply to its PublishWeights (the server restarted, the connection broke) resends it.
    pub fn publish(&self, weights: Weights) -> Result<u64, ValidationError> {
        let version = weights.version;
        let mut result = Ok(version);
        self.latest.send_if_modified(|latest| match latest {
            Some(current)
                if current.version == version
                    && current.safetensors == weights.safetensors
                    && current.model_spec == weights.model_spec =>
            {
                false
            }
            Some(current) if current.version >= version => {
                result = Err(ValidationError::new(
                    "weights",
                    format!(
                        "version {version} is not newer than the served version {}",
                        current.version
                    ),
                ));
                false
            }
            _ => {
                *latest = Some(Arc::new(weights));
                true
            }
        });
        if result.is_ok() {
            metrics::gauge!("headstart_weights_version").set(version as f64);
        }
        result
    }

    pub fn version(&self) -> u64 {
        self.latest.borrow().as_ref().map_or(0, |w| w.version)
    }

    pub fn latest(&self) -> Option<Arc<Weights>> {
        self.latest.borrow().clone()
    }

    pub fn subscribe(&self) -> watch::Receiver<Option<Arc<Weights>>> {
        self.latest.subscribe()
    }
}

/// The one version a PublishWeights stream carries: its chunks joined by the protocol's
/// [`Reassembler`], then checked against what the table serves (a model spec, some bytes).
#[derive(Debug)]
pub struct Incoming {
    reassembler: Reassembler,
    complete: Option<Weights>,
    chunks: usize,
}

impl Default for Incoming {
    fn default() -> Self {
        Self {
            reassembler: Reassembler::single(),
            complete: None,
            chunks: 0,
        }
    }
}

impl Incoming {
    pub fn push(&mut self, chunk: WeightsChunk) -> Result<(), ValidationError> {
        if self.chunks == 0 && chunk.model_spec.is_none() {
            return Err(ValidationError::new(
                "weights chunk 0",
                "model_spec is missing",
            ));
        }
        self.chunks += 1;
        if let Some(weights) = self
            .reassembler
            .push(chunk)
            .map_err(|e| ValidationError::new(e.at, e.problem))?
        {
            self.complete = Some(weights);
        }
        Ok(())
    }

    pub fn finish(self) -> Result<Weights, ValidationError> {
        let Some(weights) = self.complete else {
            return Err(ValidationError::new(
                "weights",
                if self.chunks == 0 {
                    "the stream held no chunks"
                } else {
                    "the stream ended before total_len bytes arrived"
                },
            ));
        };
        if weights.safetensors.is_empty() {
            return Err(ValidationError::new("weights", "safetensors is empty"));
        }
        Ok(weights)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytes::Bytes;

    fn weights(version: u64, byte: u8) -> Weights {
        Weights {
            version,
            model_spec: Some(headstart_proto::v1::ModelSpec::default()),
            safetensors: Bytes::from(vec![byte; 4]),
        }
    }

    #[test]
    fn the_served_version_resent_unchanged_is_accepted_other_old_versions_are_not() {
        let table = WeightsTable::default();
        let mut watcher = table.subscribe();
        assert_eq!(table.publish(weights(3, 1)), Ok(3));
        assert!(watcher.has_changed().unwrap());
        watcher.mark_unchanged();
        // The same version and bytes again: accepted, and the watchers are not woken.
        assert_eq!(table.publish(weights(3, 1)), Ok(3));
        assert!(!watcher.has_changed().unwrap());
        // The same version with other bytes, or an older version: refused.
        assert!(table.publish(weights(3, 2)).is_err());
        assert!(table.publish(weights(2, 1)).is_err());
        assert_eq!(table.publish(weights(4, 2)), Ok(4));
        assert_eq!(table.version(), 4);
    }
}
