//! A small seeded random number generator (xoshiro256++ seeded through
//! SplitMix64) so that environments and policies are deterministic per seed
//! without an outside dependency.
//!
//! Gymnasium draws from numpy's PCG64, which cannot be reproduced bit for
//! bit here; the environments match its *distributions* instead and draw in
//! the same order, with numpy's formula for a uniform
//! (`low + (high - low) * u`, `u` a 53-bit double in `[0, 1)`). The
//! conformance tests feed Gymnasium this generator's unit draws to compare
//! trajectories step by step.

/// xoshiro256++ (Blackman and Vigna), 256 bits of state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rng {
    s: [u64; 4],
}

/// One SplitMix64 step: advances `state` and returns a well-mixed word.
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator whose whole stream is determined by `seed`.
    pub fn seed_from(seed: u64) -> Self {
        let mut sm = seed;
        let s = [splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm)];
        Rng { s }
    }

    /// A generator for an independent purpose (`stream`) under the same seed,
    /// e.g. the random policy next to the environment's own noise.
    pub fn seed_stream(seed: u64, stream: u64) -> Self {
        let mut sm = stream;
        Self::seed_from(seed ^ splitmix64(&mut sm))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// A double uniform in `[0, 1)` with 53 random bits (numpy's `random()`).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// An integer uniform in `[0, n)` (Lemire's multiply-and-reject, unbiased).
    pub fn below(&mut self, n: u64) -> u64 {
        assert!(n > 0, "below(0)");
        loop {
            let m = (self.next_u64() as u128) * (n as u128);
            let low = m as u64;
            if low >= n.wrapping_neg() % n {
                return (m >> 64) as u64;
            }
        }
    }

    /// A standard normal draw (Box-Muller; one of the pair is discarded).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.unit(); // (0, 1]
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// The whole state, for checkpoints.
    pub fn state(&self) -> [u64; 4] {
        self.s
    }

    /// A generator continuing from a saved [`Self::state`].
    pub fn from_state(s: [u64; 4]) -> Self {
        Rng { s }
    }

    /// A double uniform in `[low, high)`, computed as numpy's
    /// `Generator.uniform` does: `low + (high - low) * unit()`.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.unit()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn below_is_in_range_and_covers_it() {
        let mut r = Rng::seed_from(1);
        let mut seen = [0u32; 7];
        for _ in 0..7000 {
            seen[r.below(7) as usize] += 1;
        }
        assert!(seen.iter().all(|&c| (800..1200).contains(&c)), "{seen:?}");
    }

    #[test]
    fn normal_has_unit_moments() {
        let mut r = Rng::seed_from(2);
        let xs: Vec<f64> = (0..20000).map(|_| r.normal()).collect();
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64;
        assert!(m.abs() < 0.03 && (v - 1.0).abs() < 0.04, "mean {m} var {v}");
    }

    #[test]
    fn state_round_trip_continues_the_stream() {
        let mut a = Rng::seed_from(3);
        a.next_u64();
        let mut b = Rng::from_state(a.state());
        assert_eq!(a.next_u64(), b.next_u64());
    }

    #[test]
    fn deterministic_and_seed_sensitive() {
        let a: Vec<u64> = (0..4).map({ let mut r = Rng::seed_from(7); move |_| r.next_u64() }).collect();
        let b: Vec<u64> = (0..4).map({ let mut r = Rng::seed_from(7); move |_| r.next_u64() }).collect();
        let c: Vec<u64> = (0..4).map({ let mut r = Rng::seed_from(8); move |_| r.next_u64() }).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(Rng::seed_stream(7, 1), Rng::seed_from(7));
    }

    #[test]
    fn uniform_moments() {
        let mut r = Rng::seed_from(1);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.uniform(-1.0, 3.0)).collect();
        assert!(xs.iter().all(|x| (-1.0..3.0).contains(x)));
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        // U(-1, 3): mean 1, variance 16/12; 5 standard errors.
        assert!((mean - 1.0).abs() < 5.0 * (16.0f64 / 12.0 / n as f64).sqrt(), "{mean}");
        assert!((var - 16.0 / 12.0).abs() < 0.02, "{var}");
    }
}
