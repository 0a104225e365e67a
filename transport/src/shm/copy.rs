//! Copying a message into shared memory that another core reads next.
//!
//! A plain `memcpy` into a loaned chunk is slow here: the chunk was just read by the
//! subscriber on the other core, so every cache line the publisher writes first has to be
//! fetched and invalidated there (read-for-ownership). Measured on this 2-core EPYC VM
//! (a C ring of 128 KiB chunks between two threads, 64 KiB messages): 2.6-4.3 GB/s with
//! `memcpy` against 12-16 GB/s with non-temporal (streaming) stores, which write whole lines
//! without fetching them; the subscriber's copy out ran at the same speed either way.
//! In the transport itself the publisher's copy was over half of all CPU time at 64 KiB.
//! On a 2-core Intel Xeon VM the balance is different: there the subscriber's copy out
//! pays for lines that streaming stores pushed to memory, and 64 KiB messages ran at
//! 4.4-6.9 GB/s streamed against 7.7-8.9 GB/s with plain copies (alternating binaries).
//! So only full 128 KiB chunks (messages over 96 KiB) stream, and only on AMD CPUs: on the
//! Intel VM, once the subscriber's copy out stopped faulting its pages in (`pool`), plain
//! copies won at 1 MiB too (alternating binaries, three rounds: 7.0, 12.2, 7.0 GB/s plain
//! against 5.9-6.1 GB/s streamed), while the EPYC VM went from 5.7-8.2 to 8.0-10.3 GB/s
//! with streaming. Smaller pieces keep the cached copy, which the subscriber finds in the
//! shared cache.

use std::mem::MaybeUninit;

/// Pieces from this size on are written with streaming stores.
const STREAM_MIN_BYTES: usize = 96 * 1024;

/// Fills `dst` (exactly `src.len()` long) with `src`.
pub fn to_shared(dst: &mut [MaybeUninit<u8>], src: &[u8]) {
    assert_eq!(
        dst.len(),
        src.len(),
        "destination and source lengths differ"
    );
    #[cfg(target_arch = "x86_64")]
    if src.len() >= STREAM_MIN_BYTES && streams_full_chunks() {
        // SAFETY: both ranges are `src.len()` bytes long and valid (checked above), and a
        // `&mut` destination cannot overlap a `&` source.
        unsafe { stream_copy(dst.as_mut_ptr().cast::<u8>(), src.as_ptr(), src.len()) };
        return;
    }
    // SAFETY: `MaybeUninit<u8>` has the layout of `u8`; the lengths are equal.
    let src_uninit =
        unsafe { std::slice::from_raw_parts(src.as_ptr().cast::<MaybeUninit<u8>>(), src.len()) };
    dst.copy_from_slice(src_uninit);
}

/// Whether full chunks are written with streaming stores: on AMD CPUs (see the module
/// notes for what was measured where).
#[cfg(target_arch = "x86_64")]
fn streams_full_chunks() -> bool {
    static AMD: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AMD.get_or_init(|| {
        // CPUID leaf 0: the vendor string in EBX, EDX, ECX.
        #[allow(unused_unsafe)] // `__cpuid` is safe to call on newer toolchains
        // SAFETY: CPUID exists on every x86_64 CPU.
        let leaf = unsafe { std::arch::x86_64::__cpuid(0) };
        let mut vendor = [0u8; 12];
        vendor[..4].copy_from_slice(&leaf.ebx.to_le_bytes());
        vendor[4..8].copy_from_slice(&leaf.edx.to_le_bytes());
        vendor[8..].copy_from_slice(&leaf.ecx.to_le_bytes());
        &vendor == b"AuthenticAMD"
    })
}

/// `len` bytes from `src` to `dst` with SSE2 streaming stores (SSE2 is part of every
/// x86_64 CPU, so no feature detection is needed), ending with a store fence so the bytes
/// are visible before the sample is published.
///
/// # Safety
/// `src` must be readable and `dst` writable for `len` bytes, without overlap.
#[cfg(target_arch = "x86_64")]
unsafe fn stream_copy(dst: *mut u8, src: *const u8, len: usize) {
    use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_sfence, _mm_stream_si128};
    const LINE: usize = 64;
    // Streaming stores need a 16-byte aligned destination: copy up to it normally.
    let head = dst.align_offset(16).min(len);
    let body_end = head + (len - head) / LINE * LINE;
    // SAFETY: every offset below stays under `len`; loads are unaligned-tolerant and the
    // stores are 16-byte aligned because they start at `dst + head`.
    unsafe {
        std::ptr::copy_nonoverlapping(src, dst, head);
        let mut offset = head;
        while offset < body_end {
            let from = src.add(offset).cast::<__m128i>();
            let to = dst.add(offset).cast::<__m128i>();
            let (a, b) = (_mm_loadu_si128(from), _mm_loadu_si128(from.add(1)));
            let (c, d) = (_mm_loadu_si128(from.add(2)), _mm_loadu_si128(from.add(3)));
            _mm_stream_si128(to, a);
            _mm_stream_si128(to.add(1), b);
            _mm_stream_si128(to.add(2), c);
            _mm_stream_si128(to.add(3), d);
            offset += LINE;
        }
        std::ptr::copy_nonoverlapping(src.add(body_end), dst.add(body_end), len - body_end);
        // Streaming stores are weakly ordered: fence before iceoryx2 hands the chunk over.
        _mm_sfence();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every length around the thresholds and every destination misalignment copies exactly.
    #[test]
    fn copies_every_length_and_alignment() {
        let source: Vec<u8> = (0..STREAM_MIN_BYTES * 3)
            .map(|i| (i * 7 + i / 251) as u8)
            .collect();
        let lengths = [0, 1, 15, 63, 64, 65, STREAM_MIN_BYTES - 1, STREAM_MIN_BYTES]
            .into_iter()
            .chain([
                STREAM_MIN_BYTES + 1,
                STREAM_MIN_BYTES + 63,
                STREAM_MIN_BYTES * 2 + 17,
            ]);
        // Both ways of copying, whichever this CPU's `to_shared` picks.
        let stream = |dst: &mut [MaybeUninit<u8>], src: &[u8]| {
            // SAFETY: equal lengths (sliced so below), distinct buffers.
            unsafe { stream_copy(dst.as_mut_ptr().cast::<u8>(), src.as_ptr(), src.len()) }
        };
        type Copy<'a> = &'a dyn Fn(&mut [MaybeUninit<u8>], &[u8]);
        let copies: [Copy; 2] = [&to_shared, &stream];
        for (len, copy) in lengths.flat_map(|len| copies.map(|copy| (len, copy))) {
            for misalign in 0..17 {
                let mut buffer = vec![MaybeUninit::new(0xAAu8); len + 32];
                let src = &source[misalign..misalign + len];
                copy(&mut buffer[misalign..misalign + len], src);
                // SAFETY: every byte of `buffer` was initialised above.
                let bytes: Vec<u8> = buffer.iter().map(|b| unsafe { b.assume_init() }).collect();
                assert_eq!(
                    &bytes[misalign..misalign + len],
                    src,
                    "len {len} misalign {misalign}"
                );
                assert!(
                    bytes[..misalign].iter().all(|&b| b == 0xAA),
                    "wrote before the range"
                );
                assert!(
                    bytes[misalign + len..].iter().all(|&b| b == 0xAA),
                    "wrote past the range"
                );
            }
        }
    }
}
