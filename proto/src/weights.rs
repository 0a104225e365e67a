//! The weights chunk protocol, both directions: a published version travels as chunks of at
//! most [`CHUNK_BYTES`] (the first carries the model spec, every one the version and the
//! total length), in offset order. The learner splits (PublishWeights), the buffer server
//! joins them and splits them again for every watcher (WatchWeights, the shm weights
//! stream), the actors join them.

use bytes::Bytes;

use crate::v1::{Weights, WeightsChunk};

/// Chunk size of PublishWeights and WatchWeights streams (well under the 64 MiB message limit).
pub const CHUNK_BYTES: usize = 1 << 20;

/// Chunks that do not make up a version: which chunk, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{at}: {problem}")]
pub struct ChunkError {
    /// `weights chunk 3 (version 7)`.
    pub at: String,
    pub problem: String,
}

/// Splits `weights` into chunks of at most [`CHUNK_BYTES`]; the first carries the model
/// spec. Empty weights still give one (empty) chunk, so the receiver sees the version.
pub fn to_chunks(weights: &Weights) -> Vec<WeightsChunk> {
    let blob = &weights.safetensors;
    let total_len = blob.len() as u64;
    let mut chunks = Vec::with_capacity(blob.len().div_ceil(CHUNK_BYTES).max(1));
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

/// Joins chunks into whole versions, checking that they agree and are contiguous.
///
/// A WatchWeights stream carries version after version, and a watcher may see a version
/// cut short by a newer one: [`Reassembler::stream`] starts over at every offset-0 chunk. A
/// PublishWeights stream carries exactly one version: [`Reassembler::single`] refuses a
/// second start.
#[derive(Debug)]
pub struct Reassembler {
    restart_at_zero: bool,
    /// (version, total_len, model spec) of the version being joined.
    current: Option<(u64, u64, Option<crate::v1::ModelSpec>)>,
    data: Vec<u8>,
    /// Chunks pushed so far (for the error messages).
    chunks: usize,
    started: bool,
}

impl Reassembler {
    /// For a stream of successive versions (WatchWeights).
    pub fn stream() -> Self {
        Self::new(true)
    }

    /// For a stream of one version (PublishWeights).
    pub fn single() -> Self {
        Self::new(false)
    }

    fn new(restart_at_zero: bool) -> Self {
        Self {
            restart_at_zero,
            current: None,
            data: Vec::new(),
            chunks: 0,
            started: false,
        }
    }

    /// Adds one chunk; returns the version once its last byte has arrived.
    pub fn push(&mut self, chunk: WeightsChunk) -> Result<Option<Weights>, ChunkError> {
        let place = format!("weights chunk {} (version {})", self.chunks, chunk.version);
        self.chunks += 1;
        if chunk.offset == 0 && (self.restart_at_zero || !self.started) {
            // A new version starts (a partial previous one is abandoned).
            self.current = Some((chunk.version, chunk.total_len, chunk.model_spec.clone()));
            self.data.clear();
            self.started = true;
        }
        let Some((version, total_len, _)) = &self.current else {
            let problem = if self.started {
                "the stream's version was complete already".to_owned()
            } else {
                format!(
                    "offset {} arrived before the version's first chunk",
                    chunk.offset
                )
            };
            return Err(ChunkError { at: place, problem });
        };
        let (version, total_len) = (*version, *total_len);
        if chunk.version != version || chunk.total_len != total_len {
            return Err(ChunkError {
                at: place,
                problem: format!(
                    "total_len {} in the middle of version {version} (total_len {total_len})",
                    chunk.total_len
                ),
            });
        }
        if chunk.offset != self.data.len() as u64 {
            return Err(ChunkError {
                at: place,
                problem: format!(
                    "offset {} but {} bytes came before it",
                    chunk.offset,
                    self.data.len()
                ),
            });
        }
        if self.data.len() as u64 + chunk.data.len() as u64 > total_len {
            return Err(ChunkError {
                at: place,
                problem: format!("data runs past total_len {total_len}"),
            });
        }
        self.data.extend_from_slice(&chunk.data);
        if self.data.len() as u64 != total_len {
            return Ok(None);
        }
        let (version, _, model_spec) = self.current.take().expect("a version is being joined");
        Ok(Some(Weights {
            version,
            model_spec,
            safetensors: Bytes::from(std::mem::take(&mut self.data)),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(version: u64, offset: u64, total_len: u64, data: &[u8]) -> WeightsChunk {
        WeightsChunk {
            version,
            model_spec: None,
            offset,
            total_len,
            data: Bytes::copy_from_slice(data),
        }
    }

    #[test]
    fn joins_chunks_in_order_and_rejects_gaps_and_strays() {
        let mut r = Reassembler::stream();
        assert_eq!(r.push(chunk(3, 0, 5, b"ab")).unwrap(), None);
        let done = r.push(chunk(3, 2, 5, b"cde")).unwrap().unwrap();
        assert_eq!(done.version, 3);
        assert_eq!(&done.safetensors[..], b"abcde");

        let mut r = Reassembler::stream();
        assert!(r.push(chunk(1, 2, 5, b"cde")).is_err(), "no first chunk");
        r.push(chunk(1, 0, 5, b"ab")).unwrap();
        assert!(r.push(chunk(1, 3, 5, b"de")).is_err(), "gap");
        let mut r = Reassembler::stream();
        r.push(chunk(1, 0, 5, b"ab")).unwrap();
        assert!(r.push(chunk(2, 2, 5, b"cde")).is_err(), "other version");
        let mut r = Reassembler::stream();
        r.push(chunk(1, 0, 3, b"ab")).unwrap();
        assert!(r.push(chunk(1, 2, 3, b"cd")).is_err(), "past the end");
    }

    #[test]
    fn a_watch_stream_starts_over_a_publish_stream_does_not() {
        let mut watch = Reassembler::stream();
        watch.push(chunk(1, 0, 5, b"ab")).unwrap();
        let newer = watch.push(chunk(2, 0, 2, b"xy")).unwrap().unwrap();
        assert_eq!((newer.version, &newer.safetensors[..]), (2, &b"xy"[..]));

        let mut publish = Reassembler::single();
        publish.push(chunk(1, 0, 5, b"ab")).unwrap();
        assert!(publish.push(chunk(2, 0, 2, b"xy")).is_err(), "second start");
        let mut publish = Reassembler::single();
        publish.push(chunk(1, 0, 2, b"ab")).unwrap().unwrap();
        assert!(
            publish.push(chunk(1, 2, 2, b"")).is_err(),
            "past a complete version"
        );
    }

    #[test]
    fn split_then_joined_is_the_same_weights() {
        let weights = Weights {
            version: 7,
            model_spec: Some(crate::v1::ModelSpec::default()),
            safetensors: Bytes::from(
                (0..CHUNK_BYTES * 2 + 5)
                    .map(|i| i as u8)
                    .collect::<Vec<_>>(),
            ),
        };
        let chunks = to_chunks(&weights);
        assert_eq!(chunks.len(), 3);
        assert!(chunks[1..].iter().all(|c| c.model_spec.is_none()));
        let mut r = Reassembler::single();
        let joined: Vec<Weights> = chunks
            .into_iter()
            .filter_map(|c| r.push(c).unwrap())
            .collect();
        assert_eq!(joined, vec![weights]);
        let empty = Weights {
            version: 1,
            ..Default::default()
        };
        assert_eq!(to_chunks(&empty).len(), 1);
    }
}
