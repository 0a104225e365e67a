//! The weights table: the latest policy the learner published, broadcast to every actor.

use std::sync::Arc;

use bytes::Bytes;
use headstart_proto::v1::{Weights, WeightsChunk};
use tokio::sync::watch;

use crate::validate::ValidationError;

/// Chunk size of `WatchWeights` streams.
pub const CHUNK_BYTES: usize = 1 << 20;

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
                result = Err(ValidationError(format!(
                    "weights: version {version} is not newer than the served version {}",
                    current.version
                )));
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

/// Splits weights into chunks of at most [`CHUNK_BYTES`]; the first carries the model spec.
/// Empty weights still give one (empty) chunk.
pub fn to_chunks(weights: &Weights) -> Vec<WeightsChunk> {
    let blob = &weights.safetensors;
    let total_len = blob.len() as u64;
    let mut chunks = Vec::new();
    let mut offset = 0;
    loop {
        let end = (offset + CHUNK_BYTES).min(blob.len());
        chunks.push(WeightsChunk {
            version: weights.version,
            model_spec: if offset == 0 {
                weights.model_spec.clone()
            } else {
                None
            },
            offset: offset as u64,
            total_len,
            data: blob.slice(offset..end),
        });
        offset = end;
        if offset >= blob.len() {
            return chunks;
        }
    }
}

/// Reassembles one published version from its chunks, checking that they agree and are
/// contiguous.
#[derive(Debug, Default)]
pub struct Assembler {
    version: Option<u64>,
    total_len: u64,
    model_spec: Option<headstart_proto::v1::ModelSpec>,
    data: Vec<u8>,
    chunks: usize,
}

impl Assembler {
    pub fn push(&mut self, chunk: WeightsChunk) -> Result<(), ValidationError> {
        let index = self.chunks;
        let place = format!("weights chunk {index}");
        match self.version {
            None => {
                if chunk.model_spec.is_none() {
                    return Err(ValidationError(format!("{place}: model_spec is missing")));
                }
                self.version = Some(chunk.version);
                self.total_len = chunk.total_len;
                self.model_spec = chunk.model_spec;
            }
            Some(version) => {
                if chunk.version != version || chunk.total_len != self.total_len {
                    return Err(ValidationError(format!(
                        "{place}: version {} / total_len {} differ from the first chunk's {version} / {}",
                        chunk.version, chunk.total_len, self.total_len
                    )));
                }
            }
        }
        if chunk.offset != self.data.len() as u64 {
            return Err(ValidationError(format!(
                "{place}: offset {} but {} bytes came before it",
                chunk.offset,
                self.data.len()
            )));
        }
        if self.data.len() as u64 + chunk.data.len() as u64 > self.total_len {
            return Err(ValidationError(format!(
                "{place}: data runs past total_len {}",
                self.total_len
            )));
        }
        self.data.extend_from_slice(&chunk.data);
        self.chunks += 1;
        Ok(())
    }

    pub fn finish(self) -> Result<Weights, ValidationError> {
        let Some(version) = self.version else {
            return Err(ValidationError("weights: the stream held no chunks".into()));
        };
        if self.data.len() as u64 != self.total_len {
            return Err(ValidationError(format!(
                "weights: {} bytes received, total_len says {}",
                self.data.len(),
                self.total_len
            )));
        }
        if self.data.is_empty() {
            return Err(ValidationError("weights: safetensors is empty".into()));
        }
        Ok(Weights {
            version,
            model_spec: self.model_spec,
            safetensors: Bytes::from(self.data),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
