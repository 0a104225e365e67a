//! How a stored episode's observations are held in memory: as received, or, once the
//! table's uncompressed observation bytes reach `demos.obs_memory_budget_mb`, compressed
//! row by row with LZ4.
//!
//! Row by row, not the whole episode: BC sampling reads single rows drawn at random, so a
//! row must decompress on its own (a 64x64x3 Procgen frame in a few microseconds). The
//! table holds one episode per level in Buffer_1ep mode and has no row cap there, so on
//! Procgen (12 KiB per observation) its size is set by the number of levels and the length
//! of their best episodes; the budget bounds what of it is held uncompressed. Compression
//! is lossless: every read returns the bytes that were submitted (tested).

use std::sync::Arc;

use bytes::Bytes;

/// One episode's observations, `rows` of `obs_len` bytes each.
#[derive(Debug, Clone)]
pub enum HeldObs {
    /// As received (`rows * obs_len` bytes back to back).
    Raw(Bytes),
    /// Each row LZ4-compressed on its own; shared by the episode's replicas.
    Lz4(Arc<Lz4Rows>),
}

#[derive(Debug)]
pub struct Lz4Rows {
    /// Row `i` is `data[ends[i - 1]..ends[i]]` (from 0 for the first).
    ends: Vec<usize>,
    data: Vec<u8>,
}

impl HeldObs {
    /// Compresses `observations` row by row.
    pub fn compress(observations: &[u8], obs_len: usize) -> Self {
        let mut data = Vec::with_capacity(observations.len() / 4);
        let mut ends = Vec::with_capacity(observations.len() / obs_len.max(1));
        for row in observations.chunks_exact(obs_len) {
            data.extend_from_slice(&lz4_flex::block::compress(row));
            ends.push(data.len());
        }
        data.shrink_to_fit();
        Self::Lz4(Arc::new(Lz4Rows { ends, data }))
    }

    /// Appends row `step` (`obs_len` bytes) to `out`.
    pub fn copy_row(&self, step: usize, obs_len: usize, out: &mut Vec<u8>) {
        match self {
            Self::Raw(bytes) => out.extend_from_slice(&bytes[step * obs_len..(step + 1) * obs_len]),
            Self::Lz4(rows) => {
                let start = out.len();
                out.resize(start + obs_len, 0);
                let written = lz4_flex::block::decompress_into(rows.row(step), &mut out[start..])
                    .expect("a row this table compressed decompresses");
                assert_eq!(written, obs_len, "a compressed row holds one observation");
            }
        }
    }

    /// The first `rows` rows back to back, as received.
    pub fn first_rows(&self, rows: usize, obs_len: usize) -> Bytes {
        match self {
            Self::Raw(bytes) => bytes.slice(..rows * obs_len),
            Self::Lz4(_) => {
                let mut out = Vec::with_capacity(rows * obs_len);
                for step in 0..rows {
                    self.copy_row(step, obs_len, &mut out);
                }
                Bytes::from(out)
            }
        }
    }

    /// Bytes held in memory for the observations (a shared compressed block counts in full
    /// for each holder; replicas exist only in the MiniGrid-sized filled mode).
    pub fn held_bytes(&self) -> usize {
        match self {
            Self::Raw(bytes) => bytes.len(),
            Self::Lz4(rows) => rows.data.len() + rows.ends.len() * size_of::<usize>(),
        }
    }

    pub fn is_compressed(&self) -> bool {
        matches!(self, Self::Lz4(_))
    }
}

impl Lz4Rows {
    fn row(&self, step: usize) -> &[u8] {
        let start = if step == 0 { 0 } else { self.ends[step - 1] };
        &self.data[start..self.ends[step]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compressed_rows_read_back_exactly() {
        // Frame-like rows: runs of one colour with noise, and one of pure noise.
        let obs_len = 12_288;
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut noise = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state as u8
        };
        let mut observations = Vec::new();
        for row in 0..5 {
            for i in 0..obs_len {
                let byte = if row == 4 || i % 97 == 0 {
                    noise()
                } else {
                    (i / 512) as u8
                };
                observations.push(byte);
            }
        }
        let raw = HeldObs::Raw(Bytes::from(observations.clone()));
        let lz4 = HeldObs::compress(&observations, obs_len);
        assert!(lz4.is_compressed() && lz4.held_bytes() < raw.held_bytes());
        for step in [3, 0, 4, 1] {
            let (mut a, mut b) = (vec![7], vec![7]);
            raw.copy_row(step, obs_len, &mut a);
            lz4.copy_row(step, obs_len, &mut b);
            assert_eq!(a, b);
            assert_eq!(&b[1..], &observations[step * obs_len..(step + 1) * obs_len]);
        }
        assert_eq!(
            lz4.first_rows(5, obs_len),
            Bytes::from(observations.clone())
        );
        assert_eq!(lz4.first_rows(2, obs_len), raw.first_rows(2, obs_len));
    }
}
