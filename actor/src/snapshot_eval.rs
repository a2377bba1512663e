//! The evaluator of an offline run: no actor steps an env for the replay,
//! so learning is measured in learner updates. It adopts the newest
//! snapshot and, each time the learner has made `every` more updates since
//! the last evaluation's threshold, evaluates it (its own env, its own
//! policy copy) and reports `Report::Eval` with `steps` = the updates the
//! snapshot was taken at; it ends after evaluating the budget's last.

use crate::acting::{evaluate_unless_stopped, ActingError, Evaluator};
use proto::report::Report;
use proto::transport::ParamsSubscriber;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How often an idle evaluator looks for a newer snapshot.
const POLL: Duration = Duration::from_millis(20);

/// The first multiple of `every` above `updates`: the next evaluation's threshold.
pub fn next_threshold(updates: u64, every: u64) -> u64 {
    (updates / every + 1) * every
}

/// Whether the snapshot of `updates` is evaluated, given the next
/// threshold `next` and the budget's `last` update (0 = none): (evaluate,
/// it is the last one).
pub fn due(updates: u64, next: u64, last: u64) -> (bool, bool) {
    let last_one = last > 0 && updates >= last;
    (updates >= next || last_one, last_one)
}

/// When the evaluator evaluates: every `every` learner updates (> 0) past
/// `from` (what an earlier evaluator evaluated), and the snapshot of the
/// budget's last update (`last`, 0 = none), after which it is done.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    pub every: u64,
    pub from: u64,
    pub last: u64,
    pub episodes: usize,
    pub seed: u64,
}

/// Evaluates snapshots on `schedule` until its last or `stop`; returns
/// the number of evaluations. A snapshot evaluated is the first one at or
/// past its threshold (the learner does not wait for the evaluation, so
/// several thresholds may pass during one: they count once).
pub fn run(eval: Evaluator<'_>, params: &mut ParamsSubscriber, schedule: Schedule, stop: &AtomicBool, mut report: impl FnMut(&Report)) -> Result<u64, ActingError> {
    let Schedule { every, from, last, episodes, seed } = schedule;
    assert!(every > 0, "an evaluation interval of 0 updates");
    let Evaluator { env, policy } = eval;
    let mut next = next_threshold(from, every);
    let mut evaluations = 0;
    while !stop.load(Ordering::Relaxed) {
        let Some((h, ())) = params.poll_with(|_, p| policy.load_flat(p))? else {
            std::thread::sleep(POLL);
            continue;
        };
        let (is_due, final_one) = due(h.updates, next, last);
        if !is_due {
            continue;
        }
        next = next_threshold(h.updates, every);
        let Some(ev) = evaluate_unless_stopped(env, policy, episodes, seed ^ 0xe7a1 ^ h.updates, stop)? else {
            break;
        };
        report(&Report::Eval { steps: h.updates, version: h.version, mean: ev.mean, std: ev.std, success: ev.success, episodes: ev.returns.len() });
        evaluations += 1;
        if final_one {
            break;
        }
    }
    Ok(evaluations)
}

#[cfg(test)]
mod tests {
    use super::{due, next_threshold};

    #[test]
    fn snapshots_are_evaluated_at_thresholds_and_at_the_last_update() {
        assert_eq!(due(999, 1000, 20_000), (false, false));
        assert_eq!(due(1000, 1000, 20_000), (true, false));
        assert_eq!(due(3170, 1000, 20_000), (true, false), "past a threshold: the first snapshot there");
        // The budget's last update, whether or not a threshold: then done.
        assert_eq!(due(20_000, 21_000, 20_000), (true, true));
        assert_eq!(due(2500, 3000, 2500), (true, true));
        assert_eq!(due(5000, 6000, 0), (false, false), "no budget: thresholds only");
    }

    #[test]
    fn thresholds_are_the_multiples_of_the_interval_past_the_snapshot() {
        assert_eq!(next_threshold(0, 1000), 1000);
        assert_eq!(next_threshold(999, 1000), 1000);
        assert_eq!(next_threshold(1000, 1000), 2000);
        // An evaluation that outlasted two thresholds skips them.
        assert_eq!(next_threshold(3170, 1000), 4000);
    }
}
