//! numpy's `Generator(PCG64(SeedSequence(seed)))` and `Generator.integers(low, high)`, bit for
//! bit (docs/MINIGRID.md 4.8a): what `env.reset(seed=s)` draws from in minigrid 3.x.

/// PCG64's 128-bit LCG multiplier.
const PCG_MULTIPLIER: u128 = 0x2360_ED05_1FC6_5DA4_4385_DF64_9FCC_F645;

/// numpy's PCG64 bit generator, including its one-word buffer for 32-bit draws.
#[derive(Debug, Clone)]
pub struct NumpyPcg64 {
    state: u128,
    increment: u128,
    /// The upper half of the last 64-bit draw, handed out by the next `next_u32`.
    buffered_u32: Option<u32>,
}

impl NumpyPcg64 {
    /// The generator `numpy.random.default_rng(seed)` builds.
    pub fn from_seed(seed: u64) -> Self {
        let words = seed_sequence_state(seed);
        let init_state = (u128::from(words[0]) << 64) | u128::from(words[1]);
        let init_seq = (u128::from(words[2]) << 64) | u128::from(words[3]);
        let mut rng = Self {
            state: 0,
            increment: (init_seq << 1) | 1,
            buffered_u32: None,
        };
        rng.advance();
        rng.state = rng.state.wrapping_add(init_state);
        rng.advance();
        rng
    }

    #[inline(always)]
    fn advance(&mut self) {
        self.state = self
            .state
            .wrapping_mul(PCG_MULTIPLIER)
            .wrapping_add(self.increment);
    }

    /// XSL-RR output of the advanced state.
    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        self.advance();
        let folded = ((self.state >> 64) as u64) ^ (self.state as u64);
        folded.rotate_right((self.state >> 122) as u32)
    }

    /// numpy hands out both halves of a 64-bit draw, low half first.
    #[inline(always)]
    pub fn next_u32(&mut self) -> u32 {
        if let Some(high) = self.buffered_u32.take() {
            return high;
        }
        let draw = self.next_u64();
        self.buffered_u32 = Some((draw >> 32) as u32);
        draw as u32
    }

    /// `Generator.integers(low, high)` (int64, endpoint excluded, Lemire's method).
    /// A single-value range consumes nothing. Ranges here are far below 2^32.
    #[inline(always)]
    pub fn integers(&mut self, low: i64, high: i64) -> i64 {
        debug_assert!(high > low, "empty range {low}..{high}");
        let range = (high as u64).wrapping_sub(low as u64).wrapping_sub(1);
        if range == 0 {
            return low;
        }
        let offset = if range == u64::from(u32::MAX) {
            u64::from(self.next_u32())
        } else if range < u64::from(u32::MAX) {
            self.bounded_lemire_u32(range as u32)
        } else {
            self.bounded_lemire_u64(range)
        };
        (low as u64).wrapping_add(offset) as i64
    }

    #[inline(always)]
    fn bounded_lemire_u32(&mut self, range: u32) -> u64 {
        let exclusive = range + 1;
        let mut product = u64::from(self.next_u32()) * u64::from(exclusive);
        let mut leftover = product as u32;
        if leftover < exclusive {
            let threshold = (u32::MAX - range) % exclusive;
            while leftover < threshold {
                product = u64::from(self.next_u32()) * u64::from(exclusive);
                leftover = product as u32;
            }
        }
        product >> 32
    }

    #[cold]
    fn bounded_lemire_u64(&mut self, range: u64) -> u64 {
        if range == u64::MAX {
            return self.next_u64();
        }
        let exclusive = range + 1;
        let mut product = u128::from(self.next_u64()) * u128::from(exclusive);
        let mut leftover = product as u64;
        if leftover < exclusive {
            let threshold = (u64::MAX - range) % exclusive;
            while leftover < threshold {
                product = u128::from(self.next_u64()) * u128::from(exclusive);
                leftover = product as u64;
            }
        }
        (product >> 64) as u64
    }
}

const HASH_INIT_A: u32 = 0x43b0_d7e5;
const HASH_MULT_A: u32 = 0x931e_8875;
const HASH_INIT_B: u32 = 0x8b51_f9dd;
const HASH_MULT_B: u32 = 0x58f3_8ded;
const MIX_MULT_L: u32 = 0xca01_f9dd;
const MIX_MULT_R: u32 = 0x4973_f715;
const POOL_SIZE: usize = 4;

/// `SeedSequence(seed).generate_state(4, uint64)`.
fn seed_sequence_state(seed: u64) -> [u64; 4] {
    // The seed as 32-bit words, least significant first; 0 is one zero word.
    let entropy: &[u32] = &[seed as u32, (seed >> 32) as u32];
    let entropy = if seed >> 32 == 0 {
        &entropy[..1]
    } else {
        entropy
    };

    let mut hash_const = HASH_INIT_A;
    let mut hashmix = |value: u32| {
        let mut value = value ^ hash_const;
        hash_const = hash_const.wrapping_mul(HASH_MULT_A);
        value = value.wrapping_mul(hash_const);
        value ^ (value >> 16)
    };
    let mix = |x: u32, y: u32| {
        let result = MIX_MULT_L
            .wrapping_mul(x)
            .wrapping_sub(MIX_MULT_R.wrapping_mul(y));
        result ^ (result >> 16)
    };
    let mut pool = [0u32; POOL_SIZE];
    for (i, slot) in pool.iter_mut().enumerate() {
        *slot = hashmix(entropy.get(i).copied().unwrap_or(0));
    }
    for src in 0..POOL_SIZE {
        for dst in 0..POOL_SIZE {
            if src != dst {
                let hashed = hashmix(pool[src]);
                pool[dst] = mix(pool[dst], hashed);
            }
        }
    }
    // (A u64 seed has at most two entropy words, so no words beyond the pool remain.)

    let mut hash_const = HASH_INIT_B;
    let mut out = [0u32; 8];
    for (n, word) in out.iter_mut().enumerate() {
        let mut value = pool[n % POOL_SIZE] ^ hash_const;
        hash_const = hash_const.wrapping_mul(HASH_MULT_B);
        value = value.wrapping_mul(hash_const);
        *word = value ^ (value >> 16);
    }
    std::array::from_fn(|k| u64::from(out[2 * k]) | (u64::from(out[2 * k + 1]) << 32))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pinned from numpy 2.4.6: `default_rng(s).bit_generator.random_raw(2)` and
    /// `default_rng(12345).integers(0, 7, 10)`, `.integers(-20, 3, 5)`. (The conformance
    /// tests check far more draws against live Python.)
    #[test]
    fn matches_numpy_raw_draws_and_integers() {
        let mut rng = NumpyPcg64::from_seed(0);
        assert_eq!(
            [rng.next_u64(), rng.next_u64()],
            [0xa30febcfd9c2825f, 0x4510bdf882d9d721]
        );
        let mut rng = NumpyPcg64::from_seed((1 << 40) + 7);
        assert_eq!(
            [rng.next_u64(), rng.next_u64()],
            [0xd46e9e2034de21aa, 0x415badc99c087675]
        );
        let mut rng = NumpyPcg64::from_seed(12345);
        let small: Vec<i64> = (0..10).map(|_| rng.integers(0, 7)).collect();
        assert_eq!(small, [4, 1, 5, 2, 1, 5, 4, 4, 6, 2]);
        let negative: Vec<i64> = (0..5).map(|_| rng.integers(-20, 3)).collect();
        assert_eq!(negative, [-1, -13, -7, -7, -16]);
    }
}
