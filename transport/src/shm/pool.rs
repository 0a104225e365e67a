//! Recycled buffers for the messages the subscriber copies out of shared memory (a
//! single-chunk message in one copy, a bigger one reassembled chunk by chunk).
//!
//! A fresh 64 KiB allocation per message is not free: glibc returns the freed block's pages
//! to the kernel (heap trimming), so the next copy faults them in again and the kernel
//! zeroes them first (measured: about 0.75 page faults per 64 KiB message, 90% of them in
//! the copy). Here each message owns a buffer from a small per-size-class free list, and
//! the buffer goes back when the consumer drops the last `Bytes` that refers to it. A
//! consumer that keeps messages just keeps their buffers; the pool then allocates anew.

use std::sync::{Arc, Mutex};

use bytes::Bytes;

/// Messages from this size on get pooled buffers; smaller ones are cheap to allocate.
const MIN_POOLED_BYTES: usize = 16 * 1024;
/// The largest pooled buffer (a Procgen episode is ~12 MB); bigger messages are allocated.
const MAX_POOLED_BYTES: usize = 16 << 20;
/// Buffer sizes: powers of two from `MIN_POOLED_BYTES` to `MAX_POOLED_BYTES`, so a message
/// uses at most twice its size.
const CLASSES: usize = (MAX_POOLED_BYTES / MIN_POOLED_BYTES).ilog2() as usize + 1;
/// Free buffers kept per class: up to 32, and at most this many bytes' worth (at least one
/// buffer), which bounds the pool's idle memory by size class.
const FREE_PER_CLASS: usize = 32;
const FREE_BYTES_PER_CLASS: usize = 4 << 20;

#[derive(Clone, Default)]
pub struct BufferPool {
    free: Arc<[Mutex<Vec<Vec<u8>>>; CLASSES]>,
}

impl BufferPool {
    /// A `Bytes` holding a copy of `piece`.
    pub fn copy(&self, piece: &[u8]) -> Bytes {
        let mut buffer = self.take(piece.len());
        buffer.extend_from_slice(piece);
        buffer.freeze()
    }

    /// An empty buffer with room for `len` bytes: recycled when one of its size is free.
    pub fn take(&self, len: usize) -> PoolBuffer {
        let Some(class) = class_of(len) else {
            return PoolBuffer {
                buffer: Vec::with_capacity(len),
                class: None,
            };
        };
        let recycled = self.free[class].lock().ok().and_then(|mut free| free.pop());
        let mut buffer = recycled.unwrap_or_else(|| Vec::with_capacity(class_bytes(class)));
        buffer.clear();
        PoolBuffer {
            buffer,
            class: Some((class, self.clone())),
        }
    }
}

fn class_bytes(class: usize) -> usize {
    MIN_POOLED_BYTES << class
}

/// The smallest class that holds `len` bytes, or `None` outside the pooled range.
fn class_of(len: usize) -> Option<usize> {
    if !(MIN_POOLED_BYTES..=MAX_POOLED_BYTES).contains(&len) {
        return None;
    }
    Some(len.div_ceil(MIN_POOLED_BYTES).next_power_of_two().ilog2() as usize)
}

/// Free buffers of `class` worth keeping.
fn free_limit(class: usize) -> usize {
    (FREE_BYTES_PER_CLASS / class_bytes(class)).clamp(1, FREE_PER_CLASS)
}

/// A message's buffer while it is filled; [`PoolBuffer::freeze`] makes it the message.
pub struct PoolBuffer {
    buffer: Vec<u8>,
    /// The size class and the pool it goes back to (`None`: not pooled).
    class: Option<(usize, BufferPool)>,
}

impl PoolBuffer {
    pub fn extend_from_slice(&mut self, piece: &[u8]) {
        self.buffer.extend_from_slice(piece);
    }

    /// The filled buffer as a `Bytes`; a pooled one goes back to its pool when the last
    /// `Bytes` referring to it is dropped.
    pub fn freeze(self) -> Bytes {
        match self.class {
            None => Bytes::from(self.buffer),
            Some((class, pool)) => Bytes::from_owner(PooledBuffer {
                buffer: self.buffer,
                class,
                pool,
            }),
        }
    }
}

struct PooledBuffer {
    buffer: Vec<u8>,
    class: usize,
    pool: BufferPool,
}

impl AsRef<[u8]> for PooledBuffer {
    fn as_ref(&self) -> &[u8] {
        &self.buffer
    }
}

impl Drop for PooledBuffer {
    fn drop(&mut self) {
        if let Ok(mut free) = self.pool.free[self.class].lock()
            && free.len() < free_limit(self.class)
        {
            free.push(std::mem::take(&mut self.buffer));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_cover_the_pooled_range_within_twice_the_size() {
        assert_eq!(class_of(MIN_POOLED_BYTES - 1), None);
        assert_eq!(class_of(MAX_POOLED_BYTES + 1), None);
        for len in (MIN_POOLED_BYTES..=MAX_POOLED_BYTES).step_by(9973) {
            let bytes = class_bytes(class_of(len).unwrap());
            assert!(
                len <= bytes && bytes < 2 * len.max(MIN_POOLED_BYTES),
                "len {len}"
            );
        }
        assert_eq!(class_of(MAX_POOLED_BYTES), Some(CLASSES - 1));
        assert_eq!(free_limit(0), FREE_PER_CLASS);
        assert_eq!(free_limit(CLASSES - 1), 1);
    }

    /// A dropped message's buffer is reused, and a kept one is never handed out again.
    #[test]
    fn buffers_come_back_only_when_dropped() {
        let pool = BufferPool::default();
        let first = pool.copy(&[1u8; 65536]);
        let first_address = first.as_ptr();
        let second = pool.copy(&[2u8; 65536]);
        assert_ne!(second.as_ptr(), first_address);
        let kept = first.clone();
        drop(first);
        // Still referenced by `kept`: not recycled yet.
        let third = pool.copy(&[3u8; 65536]);
        assert_ne!(third.as_ptr(), first_address);
        drop(kept);
        let fourth = pool.copy(&[4u8; 40000]);
        assert_eq!(fourth.as_ptr(), first_address);
        assert_eq!(&fourth[..], &[4u8; 40000][..]);
        assert!(second.iter().all(|&b| b == 2) && third.iter().all(|&b| b == 3));
        assert_eq!(pool.copy(b"small").as_ref(), b"small");
    }
}
