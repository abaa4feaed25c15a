//! A small, seeded, platform-independent random-number generator.
//!
//! irle's runs must be reproducible from a seed across machines and crate upgrades, so the
//! generator is defined here (SplitMix64, Steele, Lea and Flood 2014) rather than borrowed from a
//! crate whose streams may change between versions. It is not cryptographic.

/// SplitMix64: a 64-bit seeded generator whose output sequence is fixed by its seed.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose sequence is determined by `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform number in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform index in `0..n`; `n` must be positive.
    pub fn below(&mut self, n: usize) -> usize {
        debug_assert!(n > 0);
        // Lemire's multiply-shift; the tiny bias for huge n is irrelevant here.
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// An index drawn from the discrete distribution `probabilities` (which sum to about 1).
    pub fn pick(&mut self, probabilities: &[f64]) -> usize {
        let mut threshold = self.next_f64();
        for (index, p) in probabilities.iter().enumerate() {
            if threshold < *p {
                return index;
            }
            threshold -= p;
        }
        // Rounding left a sliver past the last bucket: return the last index with mass.
        probabilities.iter().rposition(|p| *p > 0.0).unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::SplitMix64;

    #[test]
    fn same_seed_same_stream_and_uniform_range() {
        let mut a = SplitMix64::new(7);
        let mut b = SplitMix64::new(7);
        for _ in 0..1000 {
            let x = a.next_f64();
            assert_eq!(x, b.next_f64());
            assert!((0.0..1.0).contains(&x));
        }
        assert_ne!(SplitMix64::new(1).next_u64(), SplitMix64::new(2).next_u64());
    }

    #[test]
    fn pick_follows_the_distribution() {
        let mut rng = SplitMix64::new(3);
        let mut counts = [0usize; 3];
        for _ in 0..30_000 {
            counts[rng.pick(&[0.2, 0.0, 0.8])] += 1;
        }
        assert_eq!(counts[1], 0);
        assert!(
            (counts[0] as f64 / 30_000.0 - 0.2).abs() < 0.02,
            "{counts:?}"
        );
    }
}
