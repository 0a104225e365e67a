//! gym 0.21's `seeding.np_random(seed)` (sha512-hashed seed into numpy's legacy MT19937
//! `RandomState`) and `RandomState.randint(low, high)` (docs/MINIGRID.md 4.8b): the RNG that
//! generated the paper's levels. NEP 19 freezes this stream, so it never drifts.

use sha2::{Digest, Sha512};

const STATE_WORDS: usize = 624;
const SHIFT_WORDS: usize = 397;
const MATRIX_A: u32 = 0x9908_b0df;
const UPPER_MASK: u32 = 0x8000_0000;
const LOWER_MASK: u32 = 0x7fff_ffff;

/// numpy's legacy `RandomState` as gym 0.21 seeds it.
#[derive(Debug, Clone)]
pub struct Gym021Mt19937 {
    state: [u32; STATE_WORDS],
    /// Next word of `state` to temper; `STATE_WORDS` means the block must be regenerated.
    index: usize,
}

impl Gym021Mt19937 {
    /// `gym.utils.seeding.np_random(seed)`.
    pub fn from_seed(seed: u64) -> Self {
        let (words, len) = gym_seed_key(seed);
        Self::from_key(&words[..len])
    }

    /// `RandomState().seed(key)` for a list of 32-bit words (MT19937 `init_by_array`).
    fn from_key(key: &[u32]) -> Self {
        let mut mt = [0u32; STATE_WORDS];
        mt[0] = 19_650_218;
        for i in 1..STATE_WORDS {
            mt[i] = 1_812_433_253u32
                .wrapping_mul(mt[i - 1] ^ (mt[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        let (mut i, mut j) = (1usize, 0usize);
        for _ in 0..STATE_WORDS.max(key.len()) {
            let mixed = (mt[i - 1] ^ (mt[i - 1] >> 30)).wrapping_mul(1_664_525);
            mt[i] = (mt[i] ^ mixed).wrapping_add(key[j]).wrapping_add(j as u32);
            i += 1;
            j += 1;
            if i >= STATE_WORDS {
                mt[0] = mt[STATE_WORDS - 1];
                i = 1;
            }
            if j >= key.len() {
                j = 0;
            }
        }
        for _ in 0..STATE_WORDS - 1 {
            let mixed = (mt[i - 1] ^ (mt[i - 1] >> 30)).wrapping_mul(1_566_083_941);
            mt[i] = (mt[i] ^ mixed).wrapping_sub(i as u32);
            i += 1;
            if i >= STATE_WORDS {
                mt[0] = mt[STATE_WORDS - 1];
                i = 1;
            }
        }
        mt[0] = 0x8000_0000;
        Self {
            state: mt,
            index: STATE_WORDS,
        }
    }

    fn regenerate(&mut self) {
        let mt = &mut self.state;
        for k in 0..STATE_WORDS {
            let y = (mt[k] & UPPER_MASK) | (mt[(k + 1) % STATE_WORDS] & LOWER_MASK);
            let twisted = (y >> 1) ^ if y & 1 == 1 { MATRIX_A } else { 0 };
            mt[k] = mt[(k + SHIFT_WORDS) % STATE_WORDS] ^ twisted;
        }
        self.index = 0;
    }

    /// One tempered 32-bit MT19937 output.
    #[inline(always)]
    pub fn next_u32(&mut self) -> u32 {
        if self.index >= STATE_WORDS {
            self.regenerate();
        }
        let mut y = self.state[self.index];
        self.index += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// `RandomState.randint(low, high)`: masked rejection sampling on 32-bit words; a
    /// single-value range consumes nothing. Ranges here are far below 2^32.
    #[inline(always)]
    pub fn randint(&mut self, low: i64, high: i64) -> i64 {
        debug_assert!(high > low, "empty range {low}..{high}");
        let range = (high as u64).wrapping_sub(low as u64).wrapping_sub(1);
        if range == 0 {
            return low;
        }
        let offset = if range <= u64::from(u32::MAX) {
            let range = range as u32;
            let mask = u32::MAX >> range.leading_zeros();
            loop {
                let value = self.next_u32() & mask;
                if value <= range {
                    break u64::from(value);
                }
            }
        } else {
            let mask = u64::MAX >> range.leading_zeros();
            loop {
                let value =
                    ((u64::from(self.next_u32()) << 32) | u64::from(self.next_u32())) & mask;
                if value <= range {
                    break value;
                }
            }
        };
        (low as u64).wrapping_add(offset) as i64
    }
}

/// gym 0.21 `hash_seed` + `_int_list_from_bigint`: the first 8 bytes of sha512 of the seed's
/// decimal string, as little-endian 32-bit words with leading zero words dropped (returned
/// as words and count, so reseeding does not allocate).
fn gym_seed_key(seed: u64) -> ([u32; 2], usize) {
    let mut decimal = [0u8; 20];
    let mut start = decimal.len();
    let mut rest = seed;
    loop {
        start -= 1;
        decimal[start] = b'0' + (rest % 10) as u8;
        rest /= 10;
        if rest == 0 {
            break;
        }
    }
    let digest = Sha512::digest(&decimal[start..]);
    let low = u32::from_le_bytes([digest[0], digest[1], digest[2], digest[3]]);
    let high = u32::from_le_bytes([digest[4], digest[5], digest[6], digest[7]]);
    match (low, high) {
        (0, 0) => ([0, 0], 1),
        (low, 0) => ([low, 0], 1),
        (low, high) => ([low, high], 2),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pinned from Python: gym 0.21's key derivation and numpy 2.4.6 `RandomState.randint`.
    #[test]
    fn matches_legacy_randomstate() {
        assert_eq!(gym_seed_key(0), ([547404849, 309914516], 2));
        assert_eq!(gym_seed_key(123456), ([2270376634, 3261853034], 2));
        let mut rng = Gym021Mt19937::from_seed(0);
        let draws: Vec<i64> = (0..9).map(|_| rng.randint(0, 7)).collect();
        assert_eq!(draws, [0, 6, 6, 3, 5, 4, 3, 6, 6]);
        let negative: Vec<i64> = (0..4).map(|_| rng.randint(-20, 3)).collect();
        assert_eq!(negative, [1, -17, -11, -11]);
        let mut rng = Gym021Mt19937::from_seed(123456);
        let draws: Vec<i64> = (0..9).map(|_| rng.randint(0, 7)).collect();
        assert_eq!(draws, [2, 1, 5, 2, 2, 2, 4, 4, 1]);
    }
}
