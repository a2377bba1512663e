//! What `tcl launch` shows while a run goes: in a terminal an `indicatif`
//! bar of its budget (env steps online, learner updates offline) with rate
//! and ETA, the other figures (updates/s, return, eval, lag) beside it;
//! elsewhere (a log, CI) one plain line every 10 s. It also warns once when
//! the budget, at the rate measured over the first minute, would take
//! longer than a day.

pub use crate::budget::Budget;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::time::{Duration, Instant};

/// Seconds of measuring before the budget's duration is judged.
const RATE_AFTER: Duration = Duration::from_secs(60);
/// A budget longer than this at the measured rate gets a warning.
pub const LONG_RUN: Duration = Duration::from_secs(24 * 3600);

/// The launcher's progress display.
pub struct StatusBar {
    bar: Option<ProgressBar>,
    budget: Budget,
    total: u64,
    start: Instant,
    start_done: u64,
    last_line: Instant,
    warned: bool,
}

/// The warning for `left` of a `budget` at `rate` a second, if it takes longer than [`LONG_RUN`].
pub fn long_run_warning(budget: Budget, left: u64, rate: f64) -> Option<String> {
    if rate <= 0.0 || !rate.is_finite() {
        return None;
    }
    let secs = left as f64 / rate;
    (secs > LONG_RUN.as_secs_f64()).then(|| {
        format!(
            "warning: {left} {unit} left at the measured {rate:.1} {unit}/s will take {:.1} days; lower {key}, or run the learner on a GPU (learner.device = \"cuda\")",
            secs / 86400.0,
            unit = budget.unit(),
            key = budget.key(),
        )
    })
}

impl StatusBar {
    /// `total` of the run's `budget` (0 = until stopped), `done` already; a bar when `tty`.
    pub fn new(budget: Budget, total: u64, done: u64, tty: bool) -> StatusBar {
        let bar = tty.then(|| {
            let b = if total > 0 { ProgressBar::new(total) } else { ProgressBar::new_spinner() };
            b.set_draw_target(ProgressDrawTarget::stderr_with_hz(4));
            let template = if total > 0 {
                format!("{{elapsed_precise}} [{{bar:28.cyan/blue}}] {{human_pos}}/{{human_len}} {} {{rate}} ETA {{eta}} | {{msg}}", budget.unit())
            } else {
                format!("{{elapsed_precise}} {{spinner}} {{human_pos}} {} {{rate}} | {{msg}}", budget.unit())
            };
            let style = ProgressStyle::with_template(&template)
                .expect("a valid template")
                .with_key("rate", |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.0}/s", s.per_sec());
                })
                .progress_chars("=> ");
            b.set_style(style);
            b.set_position(done);
            b.reset_eta();
            b
        });
        StatusBar { bar, budget, total, start: Instant::now(), start_done: done, last_line: Instant::now(), warned: false }
    }

    /// The run has done `done` of its budget; `figures` is the rest of the status line.
    pub fn update(&mut self, done: u64, figures: &str) {
        match &self.bar {
            Some(b) => {
                b.set_position(done);
                b.set_message(figures.to_string());
            }
            None if self.last_line.elapsed() >= Duration::from_secs(10) => {
                self.last_line = Instant::now();
                eprintln!("{}", self.plain_line(done, figures));
            }
            None => {}
        }
        if !self.warned && self.total > 0 && self.start.elapsed() >= RATE_AFTER {
            self.warned = true;
            let rate = done.saturating_sub(self.start_done) as f64 / self.start.elapsed().as_secs_f64();
            if let Some(w) = long_run_warning(self.budget, self.total.saturating_sub(done), rate) {
                self.println(&w);
            }
        }
    }

    /// The line written every 10 s without a terminal.
    fn plain_line(&self, done: u64, figures: &str) -> String {
        format!("[{done:>7}/{} {}] {figures}", self.total, self.budget.unit())
    }

    /// A line above the bar (or plain).
    pub fn println(&self, line: &str) {
        match &self.bar {
            Some(b) => b.println(line),
            None => eprintln!("{line}"),
        }
    }

    /// Leaves the bar where it ended.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.abandon();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_budget_longer_than_a_day_is_warned_of() {
        // pen-touch at 1M env steps and ~4 steps/s (an update each, on CPU).
        let w = long_run_warning(Budget::EnvSteps, 1_000_000, 4.0).unwrap();
        assert!(w.contains("2.9 days") && w.contains("env steps/s") && w.contains("actor.total_env_steps") && w.contains("cuda"), "{w}");
        assert!(long_run_warning(Budget::EnvSteps, 15_000, 60.0).is_none());
        assert!(long_run_warning(Budget::EnvSteps, 1_000, 0.0).is_none());
        let w = long_run_warning(Budget::Updates, 1_000_000, 1.0).unwrap();
        assert!(w.contains("updates/s") && w.contains("learner.max_updates"), "{w}");
    }

    #[test]
    fn an_offline_run_counts_its_updates_an_online_one_its_env_steps() {
        assert_eq!(Budget::of(0), Budget::Updates);
        assert_eq!(Budget::of(2), Budget::EnvSteps);
        let offline = StatusBar::new(Budget::Updates, 100_000, 0, false);
        assert_eq!(offline.plain_line(1624, "episodes 0"), "[   1624/100000 updates] episodes 0");
        let online = StatusBar::new(Budget::EnvSteps, 15_000, 200, false);
        assert_eq!(online.plain_line(800, "x"), "[    800/15000 env steps] x");
    }
}
