//! Fair ingest. iceoryx2's subscriber always serves its first connection
//! first, so a replay that takes only as many frames as the rate limiter
//! allows would feed one actor and starve the others. Instead the replay
//! empties every actor's queue into this bounded staging area (when it has
//! room) and inserts from it round-robin across actors. While staging is
//! full the replay takes nothing, so actors still feel backpressure.

use proto::transport::{Frame, Mark};
use proto::wire::TransitionHeader;
use std::collections::VecDeque;

/// One actor's staged transitions: headers, and their obs ++ action ++
/// state floats back to back (no allocation per transition).
#[derive(Default)]
struct Queue {
    headers: VecDeque<TransitionHeader>,
    /// Per transition: its sender mark, and whether it ends its frame.
    marks: VecDeque<(Mark, bool)>,
    data: VecDeque<f32>,
}

/// Transitions taken from shared memory and not yet stored, per actor.
pub struct Staging {
    queues: Vec<Queue>,
    /// The transition being handed to `insert`, contiguous.
    scratch: Vec<f32>,
    total: usize,
    capacity: usize,
    next: usize,
}

impl Staging {
    /// Holds up to about `capacity` transitions (a drain may overshoot by
    /// what the shared-memory queues held).
    pub fn new(capacity: usize) -> Staging {
        Staging { queues: Vec::new(), scratch: Vec::new(), total: 0, capacity, next: 0 }
    }

    /// True when the replay may take more frames from shared memory.
    pub fn has_room(&self) -> bool {
        self.total < self.capacity
    }

    pub fn len(&self) -> usize {
        self.total
    }

    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    /// Copies a received transition in.
    pub fn push(&mut self, f: &Frame<'_>) {
        let a = f.header.actor as usize;
        if self.queues.len() <= a {
            self.queues.resize_with(a + 1, Queue::default);
        }
        let q = &mut self.queues[a];
        q.headers.push_back(*f.header);
        q.marks.push_back((f.mark, f.frame_end));
        q.data.extend(f.obs);
        q.data.extend(f.action);
        q.data.extend(f.state);
        self.total += 1;
    }

    /// Hands up to `budget` transitions to `insert` (with their sender
    /// marks), one actor after the other (each actor's in their order).
    /// Returns how many.
    pub fn pop_fair(&mut self, budget: u64, mut insert: impl FnMut(&TransitionHeader, &[f32], &[f32], &[f32], Mark)) -> u64 {
        let mut n = 0;
        let k = self.queues.len();
        let mut idle = 0;
        // The actor whose frame is half taken: its rest goes first, budget
        // or not (a frame holds at most 2 x envs_per_actor transitions).
        let mut rest_of: Option<usize> = None;
        while (n < budget || rest_of.is_some()) && self.total > 0 && idle < k {
            let a = rest_of.unwrap_or_else(|| {
                let a = self.next % k;
                self.next = (self.next + 1) % k;
                a
            });
            let q = &mut self.queues[a];
            match q.headers.pop_front() {
                Some(h) => {
                    let (mark, end) = q.marks.pop_front().expect("one mark per header");
                    self.scratch.clear();
                    self.scratch.extend(q.data.drain(..h.payload_len()));
                    let (obs, rest) = self.scratch.split_at(h.obs_dim as usize);
                    let (act, state) = rest.split_at(h.act_dim as usize);
                    insert(&h, obs, act, state, mark);
                    self.total -= 1;
                    n += 1;
                    idle = 0;
                    rest_of = if end { None } else { Some(a) };
                }
                None => {
                    rest_of = None;
                    idle += 1;
                }
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pops_round_robin_in_per_actor_order() {
        let mut s = Staging::new(100);
        let obs = [0.0f32; 2];
        let act = [0.0f32; 1];
        // Actor 0 floods, actor 1 sends two.
        for (actor, step) in [(0, 0), (0, 1), (0, 2), (0, 3), (1, 0), (1, 1)] {
            let h = TransitionHeader { actor, step, obs_dim: 2, act_dim: 1, ..Default::default() };
            s.push(&Frame { header: &h, obs: &obs, action: &act, state: &[], mark: Mark { sender: 1, next: step + 1 }, frame_end: true });
        }
        let mut got = Vec::new();
        assert_eq!(s.pop_fair(4, |h, _, _, _, m| got.push((h.actor, h.step, m.next))), 4);
        assert_eq!(got, vec![(0, 0, 1), (1, 0, 1), (0, 1, 2), (1, 1, 2)]);
        got.clear();
        assert_eq!(s.pop_fair(10, |h, _, _, _, m| got.push((h.actor, h.step, m.next))), 2);
        assert_eq!(got, vec![(0, 2, 3), (0, 3, 4)]);
        assert!(s.is_empty());
    }

    #[test]
    fn a_frame_is_taken_whole_whatever_the_budget() {
        // Actor 0's frame 7 holds two transitions (a step and its final
        // observation): a budget of 1 still takes both, never half.
        let mut s = Staging::new(100);
        for (actor, step, next, end) in [(0, 5, 7, false), (0, 6, 8, true), (1, 0, 1, true)] {
            let h = TransitionHeader { actor, step, obs_dim: 1, ..Default::default() };
            s.push(&Frame { header: &h, obs: &[0.0], action: &[], state: &[], mark: Mark { sender: 1, next }, frame_end: end });
        }
        let mut got = Vec::new();
        assert_eq!(s.pop_fair(1, |h, _, _, _, m| got.push((h.actor, h.step, m.next))), 2);
        assert_eq!(got, vec![(0, 5, 7), (0, 6, 8)]);
        assert_eq!(s.len(), 1);
    }

    #[test]
    fn room_is_bounded() {
        let mut s = Staging::new(2);
        let h = TransitionHeader { obs_dim: 1, ..Default::default() };
        let f = Frame { header: &h, obs: &[1.0], action: &[], state: &[], mark: Mark::default(), frame_end: true };
        s.push(&f);
        assert!(s.has_room());
        s.push(&f);
        assert!(!s.has_room());
    }
}
