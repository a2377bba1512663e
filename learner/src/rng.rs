//! The learner's own random numbers: a SplitMix64 stream per purpose,
//! derived from (seed, stream id). Initial weights and the target-policy
//! noise of update u come from such streams, so they depend on nothing but
//! the seed and u — not on torch's process-global generator, which other
//! threads may draw from — and a resumed learner draws the same noise.

use tch::{Device, Tensor};

/// SplitMix64 (Steele, Lea, Flood 2014): 64-bit state, one multiply-xorshift
/// chain per output.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl SplitMix64 {
    /// The stream `stream` of `seed`.
    pub fn new(seed: u64, stream: u64) -> Self {
        SplitMix64(mix(seed ^ mix(stream.wrapping_add(0x632b_e59b_d9b4_e019))))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix(self.0)
    }

    /// Uniform in the open interval (0, 1), 24 bits.
    pub fn open01(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 + 0.5) * (1.0 / 16_777_216.0)
    }

    /// `n` uniforms in (lo, hi).
    pub fn uniform(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| lo + (hi - lo) * self.open01()).collect()
    }

    /// Standard normal samples of `shape` on `device`:
    /// sqrt(2) erfinv(2u - 1) of uniforms u in (0, 1).
    pub fn normal(&mut self, shape: &[i64], device: Device) -> Tensor {
        let n: i64 = shape.iter().product();
        let u = self.uniform(n as usize, -1.0, 1.0);
        // A uniform that rounds to +-1 in f32 would give erfinv = +-inf:
        // keep it one f32 step inside.
        let edge = 1.0 - (f32::EPSILON / 2.0) as f64;
        let t = Tensor::from_slice(&u).view(shape).to_device(device).clamp(-edge, edge);
        t.erfinv() * std::f64::consts::SQRT_2
    }
}

/// Stream id from a name (FNV-1a), for per-group initialisation streams.
pub fn stream_id(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4)
            .map({
                let mut r = SplitMix64::new(1, 2);
                move |_| r.next_u64()
            })
            .collect();
        let b: Vec<u64> = (0..4)
            .map({
                let mut r = SplitMix64::new(1, 2);
                move |_| r.next_u64()
            })
            .collect();
        let c: Vec<u64> = (0..4)
            .map({
                let mut r = SplitMix64::new(1, 3);
                move |_| r.next_u64()
            })
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn normal_is_finite_at_the_edges() {
        let t = Tensor::from_slice(&[1.0f32, -1.0, 0.99999994]).clamp(-(1.0 - (f32::EPSILON / 2.0) as f64), 1.0 - (f32::EPSILON / 2.0) as f64);
        let x = t.erfinv();
        assert!(bool::try_from(x.isfinite().all()).unwrap(), "{x}");
        let big = SplitMix64::new(9, 1).normal(&[1 << 22], Device::Cpu);
        assert!(bool::try_from(big.isfinite().all()).unwrap());
    }

    #[test]
    fn normal_has_unit_moments() {
        let x = SplitMix64::new(5, 0).normal(&[200_000], Device::Cpu);
        let mean = x.mean(Kind::Float).double_value(&[]);
        let std = x.std(true).double_value(&[]);
        assert!(mean.abs() < 0.01 && (std - 1.0).abs() < 0.01, "{mean} {std}");
        let tail = x.abs().gt(1.96).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
        assert!((tail - 0.05).abs() < 0.003, "{tail}");
    }
}
