//! The samples-per-insert rate limiter, with Reverb's SampleToInsertRatio
//! semantics: below `min_size` inserts are free and sampling waits; above it,
//! `diff = inserts * spi - samples` must stay within
//! `[offset - tolerance, offset + tolerance]` (offset = spi * min_size):
//! an insert that would push it above waits for samples, a sample that would
//! push it below waits for inserts. `spi = 0` turns the ratio off.

use serde::{Deserialize, Serialize};

/// Counters that a checkpoint saves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LimiterState {
    pub inserts: u64,
    pub samples: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RateLimiter {
    spi: f64,
    min_size: usize,
    min_diff: f64,
    max_diff: f64,
    state: LimiterState,
}

/// Why a limiter cannot be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LimiterError {
    #[error("replay.spi_tolerance = {tolerance} is too small for samples_per_insert = {spi} and {per_sample} transitions per batch: need 2 x tolerance >= spi + per batch, else inserts and samples can both block")]
    Deadlock { tolerance: f64, spi: f64, per_sample: u64 },
}

impl RateLimiter {
    /// `per_sample` is the largest sample taken at once (transitions per batch).
    pub fn new(spi: f64, min_size: usize, tolerance: f64, per_sample: u64) -> Result<RateLimiter, LimiterError> {
        if spi > 0.0 && 2.0 * tolerance < spi + per_sample as f64 {
            return Err(LimiterError::Deadlock { tolerance, spi, per_sample });
        }
        let offset = spi * min_size as f64;
        Ok(RateLimiter {
            spi,
            min_size,
            min_diff: offset - tolerance,
            max_diff: offset + tolerance,
            state: LimiterState::default(),
        })
    }

    fn diff(&self) -> f64 {
        self.state.inserts as f64 * self.spi - self.state.samples as f64
    }

    /// May one more transition be inserted into a store of `size`?
    pub fn can_insert(&self, size: usize) -> bool {
        self.spi == 0.0 || size < self.min_size || self.diff() + self.spi <= self.max_diff
    }

    /// How many inserts are allowed now, before any sample (capped).
    pub fn insert_budget(&self, size: usize, cap: u64) -> u64 {
        if self.spi == 0.0 {
            return cap;
        }
        let below_min = self.min_size.saturating_sub(size) as u64;
        let room = ((self.max_diff - self.diff()) / self.spi).floor().max(0.0) as u64;
        below_min.max(room).min(cap)
    }

    /// May `k` transitions be sampled from a store of `size`?
    pub fn can_sample(&self, size: usize, k: u64) -> bool {
        size >= self.min_size && (self.spi == 0.0 || self.diff() - k as f64 >= self.min_diff)
    }

    pub fn on_insert(&mut self) {
        self.state.inserts += 1;
    }

    pub fn on_sample(&mut self, k: u64) {
        self.state.samples += k;
    }

    pub fn state(&self) -> LimiterState {
        self.state
    }

    /// Restores counters from a checkpoint. The samples counter is moved
    /// into the allowed window, so a restored limiter can always make
    /// progress (Reverb issue #103: a restore must not leave both inserts and
    /// samples blocked).
    pub fn restore(&mut self, s: LimiterState) {
        self.state = s;
        if self.spi > 0.0 {
            let target = self.diff().clamp(self.min_diff, self.max_diff - self.spi);
            self.state.samples = (self.state.inserts as f64 * self.spi - target).max(0.0) as u64;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_sampling_below_min_size_and_inserts_when_ahead() {
        let mut l = RateLimiter::new(2.0, 10, 20.0, 4).unwrap();
        for size in 0..10 {
            assert!(l.can_insert(size));
            assert!(!l.can_sample(size, 4));
            l.on_insert();
        }
        // At min size: diff = 20 = offset; inserts allowed up to offset + 20.
        let mut size = 10;
        while l.can_insert(size) {
            l.on_insert();
            size += 1;
        }
        assert_eq!(size, 20, "inserts stop once diff + spi would exceed offset + tolerance");
        assert!(l.can_sample(size, 4));
        // Sampling releases inserts.
        l.on_sample(4);
        assert!(l.can_insert(size));
        // Sampling alone runs dry at offset - tolerance.
        let mut n = 0;
        while l.can_sample(size, 4) {
            l.on_sample(4);
            n += 1;
        }
        assert!(n > 0);
        assert!(l.diff() - 4.0 < l.min_diff && l.diff() >= l.min_diff);
        assert!(l.can_insert(size), "when sampling is blocked, inserting must be allowed");
    }

    #[test]
    fn insert_budget_matches_can_insert() {
        let mut l = RateLimiter::new(2.0, 10, 20.0, 4).unwrap();
        let mut size = 0;
        for _ in 0..5 {
            let b = l.insert_budget(size, 1000);
            for _ in 0..b {
                assert!(l.can_insert(size), "budget {b} allowed a blocked insert");
                l.on_insert();
                size += 1;
            }
            assert!(!l.can_insert(size) || l.insert_budget(size, 1000) > 0);
            l.on_sample(4);
        }
    }

    #[test]
    fn never_both_blocked() {
        let mut l = RateLimiter::new(8.0, 5, 10.0, 12).unwrap();
        let mut size = 0;
        let mut rng = proto::rng::Rng::seed_from(4);
        for _ in 0..10_000 {
            let ins = l.can_insert(size);
            let smp = l.can_sample(size, 12);
            assert!(ins || smp, "deadlock at {:?}", l.state());
            if ins && (!smp || rng.below(2) == 0) {
                l.on_insert();
                size += 1;
            } else {
                l.on_sample(12);
            }
        }
    }

    #[test]
    fn tolerance_too_small_is_rejected() {
        assert!(matches!(RateLimiter::new(8.0, 5, 5.0, 12), Err(LimiterError::Deadlock { .. })));
        assert!(RateLimiter::new(0.0, 5, 0.0, 12).is_ok());
    }

    #[test]
    fn restore_never_deadlocks() {
        // A checkpoint taken far ahead on either side still leaves progress.
        for (inserts, samples) in [(1000, 0), (1000, 100_000), (0, 5000), (50, 400)] {
            let mut l = RateLimiter::new(8.0, 5, 10.0, 12).unwrap();
            l.restore(LimiterState { inserts, samples });
            let size = 100;
            assert!(l.can_insert(size) || l.can_sample(size, 12), "stuck after restore {inserts}/{samples}");
            assert_eq!(l.state().inserts, inserts);
        }
    }
}
