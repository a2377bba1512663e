//! A dead-man's switch for acting on hardware: fed on every fresh
//! parameter snapshot, it expires when none arrived for `timeout` (a
//! learner that is gone publishes none). The actor process
//! checks it between steps; on expiry it sends a safe-stop to every
//! [`super::ExecEnv`] (through an [`super::ExecHandle`]) and pauses
//! until the watchdog is fed again.

use std::time::{Duration, Instant};

/// See the module docs. Not a thread: whoever steps calls [`Watchdog::poll`].
#[derive(Debug, Clone)]
pub struct Watchdog {
    timeout: Duration,
    last_feed: Instant,
    /// Whether the current expiry has been reported by `poll`.
    reported: bool,
    expiries: u64,
}

/// What [`Watchdog::poll`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WatchState {
    /// Fed within the timeout: keep acting.
    Fresh,
    /// Expired, and this is the first poll to see it: send the safe-stop now.
    JustExpired,
    /// Still expired (the safe-stop was already sent): stay paused.
    Expired,
}

impl Watchdog {
    /// A watchdog that counts as fed now.
    pub fn new(timeout: Duration) -> Self {
        Self::new_at(timeout, Instant::now())
    }

    /// As [`Watchdog::new`], fed at `now`.
    pub fn new_at(timeout: Duration, now: Instant) -> Self {
        Self { timeout, last_feed: now, reported: false, expiries: 0 }
    }

    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// A fresh snapshot arrived: the clock restarts.
    pub fn feed(&mut self) {
        self.feed_at(Instant::now());
    }

    pub fn feed_at(&mut self, now: Instant) {
        self.last_feed = now;
        self.reported = false;
    }

    /// No fresh snapshot for longer than the timeout.
    pub fn expired(&self) -> bool {
        self.expired_at(Instant::now())
    }

    pub fn expired_at(&self, now: Instant) -> bool {
        now.saturating_duration_since(self.last_feed) > self.timeout
    }

    /// Time since the last feed.
    pub fn since_feed(&self) -> Duration {
        self.last_feed.elapsed()
    }

    /// Time left before expiry (zero once expired).
    pub fn remaining(&self) -> Duration {
        self.timeout.saturating_sub(self.last_feed.elapsed())
    }

    /// Checks the watchdog, reporting each expiry once as
    /// [`WatchState::JustExpired`].
    pub fn poll(&mut self) -> WatchState {
        self.poll_at(Instant::now())
    }

    pub fn poll_at(&mut self, now: Instant) -> WatchState {
        if !self.expired_at(now) {
            return WatchState::Fresh;
        }
        if self.reported {
            return WatchState::Expired;
        }
        self.reported = true;
        self.expiries += 1;
        WatchState::JustExpired
    }

    /// How many expiries `poll` has reported.
    pub fn expiries(&self) -> u64 {
        self.expiries
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expires_after_the_timeout_and_reports_each_expiry_once() {
        let t0 = Instant::now();
        let mut w = Watchdog::new_at(Duration::from_secs(2), t0);
        assert!(!w.expired_at(t0 + Duration::from_millis(1999)));
        assert_eq!(w.poll_at(t0 + Duration::from_secs(1)), WatchState::Fresh);
        assert!(w.expired_at(t0 + Duration::from_millis(2001)));
        assert_eq!(w.poll_at(t0 + Duration::from_secs(3)), WatchState::JustExpired);
        assert_eq!(w.poll_at(t0 + Duration::from_secs(4)), WatchState::Expired);
        w.feed_at(t0 + Duration::from_secs(5));
        assert_eq!(w.poll_at(t0 + Duration::from_secs(6)), WatchState::Fresh);
        assert_eq!(w.poll_at(t0 + Duration::from_secs(8)), WatchState::JustExpired);
        assert_eq!(w.expiries(), 2);
    }
}
