//! Reassembling published weights from a `WatchWeights` stream: chunks of one version arrive
//! in order (offset 0 first, carrying the model spec) until `total_len` bytes are there.

use headstart_proto::v1::WeightsChunk;

use crate::error::ActorError;

/// One whole published version.
#[derive(Debug, Clone, PartialEq)]
pub struct Published {
    pub version: u64,
    pub safetensors: Vec<u8>,
}

/// Collects chunks until a version is complete.
#[derive(Debug, Default)]
pub struct Reassembler {
    current: Option<(u64, u64)>,
    data: Vec<u8>,
}

impl Reassembler {
    /// Adds one chunk; returns the version once its last byte has arrived.
    pub fn push(&mut self, chunk: WeightsChunk) -> Result<Option<Published>, ActorError> {
        if chunk.offset == 0 {
            // A new version starts (a partial previous one is abandoned).
            self.current = Some((chunk.version, chunk.total_len));
            self.data.clear();
        }
        let Some((version, total_len)) = self.current else {
            return Err(ActorError::Weights(format!(
                "chunk of version {} at offset {} arrived before its first chunk",
                chunk.version, chunk.offset
            )));
        };
        if chunk.version != version || chunk.total_len != total_len {
            return Err(ActorError::Weights(format!(
                "chunk of version {} (total_len {}) in the middle of version {version} (total_len {total_len})",
                chunk.version, chunk.total_len
            )));
        }
        if chunk.offset != self.data.len() as u64 {
            return Err(ActorError::Weights(format!(
                "version {version}: chunk at offset {} but {} bytes came before it",
                chunk.offset,
                self.data.len()
            )));
        }
        if self.data.len() as u64 + chunk.data.len() as u64 > total_len {
            return Err(ActorError::Weights(format!(
                "version {version}: chunk data runs past total_len {total_len}"
            )));
        }
        self.data.extend_from_slice(&chunk.data);
        if self.data.len() as u64 == total_len {
            self.current = None;
            return Ok(Some(Published {
                version,
                safetensors: std::mem::take(&mut self.data),
            }));
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytes::Bytes;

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
        let mut r = Reassembler::default();
        assert_eq!(r.push(chunk(3, 0, 5, b"ab")).unwrap(), None);
        let done = r.push(chunk(3, 2, 5, b"cde")).unwrap().unwrap();
        assert_eq!(done.version, 3);
        assert_eq!(done.safetensors, b"abcde");

        let mut r = Reassembler::default();
        assert!(r.push(chunk(1, 2, 5, b"cde")).is_err(), "no first chunk");
        r.push(chunk(1, 0, 5, b"ab")).unwrap();
        assert!(r.push(chunk(1, 3, 5, b"de")).is_err(), "gap");
        let mut r = Reassembler::default();
        r.push(chunk(1, 0, 5, b"ab")).unwrap();
        assert!(r.push(chunk(2, 2, 5, b"cde")).is_err(), "other version");
        let mut r = Reassembler::default();
        r.push(chunk(1, 0, 3, b"ab")).unwrap();
        assert!(r.push(chunk(1, 2, 3, b"cd")).is_err(), "past the end");
    }
}
