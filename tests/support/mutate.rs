// Damaged copies of a valid file, for the parsers' property tests (included by path from
// each crate's tests, so every parser is tested against the same damage): every
// truncation length up to a bound plus evenly spaced ones beyond it, single bit flips,
// runs of random bytes, a huge length (2^60) written over random offsets, and wholly
// random inputs. Deterministic: the generator is seeded explicitly.

/// Inputs derived from `valid`, all different from it, at least `count`, from `seed`.
pub fn mutants(valid: &[u8], seed: u64, count: usize) -> Vec<Vec<u8>> {
    let mut rng = SplitMix(seed);
    let mut out = Vec::with_capacity(count + 256);
    // Truncations: every length up to 256, then evenly spaced ones.
    let step = (valid.len() / (count / 4).max(1)).max(1);
    for len in (0..valid.len().min(256)).chain((256..valid.len()).step_by(step)) {
        out.push(valid[..len].to_vec());
    }
    while out.len() < count {
        let mut bytes = valid.to_vec();
        match rng.below(5) {
            0 | 1 if !bytes.is_empty() => {
                for _ in 0..=rng.below(3) {
                    let at = rng.below(bytes.len());
                    bytes[at] ^= 1 << rng.below(8);
                }
            }
            2 if !bytes.is_empty() => {
                let at = rng.below(bytes.len());
                let end = (at + 1 + rng.below(16)).min(bytes.len());
                bytes[at..end]
                    .iter_mut()
                    .for_each(|b| *b = rng.next() as u8);
            }
            3 if bytes.len() >= 8 => {
                let at = rng.below(bytes.len() - 7);
                bytes[at..at + 8].copy_from_slice(&(1u64 << 60).to_le_bytes());
            }
            _ => {
                bytes = (0..rng.below(512)).map(|_| rng.next() as u8).collect();
            }
        }
        // A random overwrite can reproduce the original; only damage counts.
        if bytes != valid {
            out.push(bytes);
        }
    }
    out
}

/// SplitMix64: tiny, seedable, good enough to pick offsets.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// A global allocator that refuses any single allocation over 1 GiB, so a parser that
/// sizes a buffer from an unchecked length field (2^60) fails its test (the process
/// aborts with "memory allocation of N bytes failed") instead of passing by luck.
pub struct CappedAlloc;

const MAX_ALLOCATION: usize = 1 << 30;

unsafe impl std::alloc::GlobalAlloc for CappedAlloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOCATION {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { std::alloc::System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: `ptr` came from `alloc` above, i.e. from the system allocator.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}
