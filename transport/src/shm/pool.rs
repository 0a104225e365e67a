//! Recycled buffers for the messages the subscriber copies out of shared memory.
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
/// Buffer sizes: powers of two from `MIN_POOLED_BYTES` up to one shm chunk, so a message
/// uses at most twice its size.
const CLASSES: usize = (super::CHUNK_BYTES / MIN_POOLED_BYTES).ilog2() as usize + 1;
/// Free buffers kept per class (bounds the pool's idle memory to a few MiB).
const FREE_PER_CLASS: usize = 32;

#[derive(Clone, Default)]
pub struct BufferPool {
    free: Arc<[Mutex<Vec<Vec<u8>>>; CLASSES]>,
}

impl BufferPool {
    /// A `Bytes` holding a copy of `piece`.
    pub fn copy(&self, piece: &[u8]) -> Bytes {
        let Some(class) = class_of(piece.len()) else {
            return Bytes::copy_from_slice(piece);
        };
        let recycled = self.free[class].lock().ok().and_then(|mut free| free.pop());
        let mut buffer = recycled.unwrap_or_else(|| Vec::with_capacity(class_bytes(class)));
        buffer.clear();
        buffer.extend_from_slice(piece);
        Bytes::from_owner(PooledBuffer {
            buffer,
            class,
            pool: self.clone(),
        })
    }
}

fn class_bytes(class: usize) -> usize {
    MIN_POOLED_BYTES << class
}

/// The smallest class that holds `len` bytes, or `None` outside the pooled range.
fn class_of(len: usize) -> Option<usize> {
    if !(MIN_POOLED_BYTES..=super::CHUNK_BYTES).contains(&len) {
        return None;
    }
    Some(len.div_ceil(MIN_POOLED_BYTES).next_power_of_two().ilog2() as usize)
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
            && free.len() < FREE_PER_CLASS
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
        assert_eq!(class_of(super::super::CHUNK_BYTES + 1), None);
        for len in (MIN_POOLED_BYTES..=super::super::CHUNK_BYTES).step_by(997) {
            let bytes = class_bytes(class_of(len).unwrap());
            assert!(
                len <= bytes && bytes < 2 * len.max(MIN_POOLED_BYTES),
                "len {len}"
            );
        }
        assert_eq!(class_of(super::super::CHUNK_BYTES), Some(CLASSES - 1));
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
