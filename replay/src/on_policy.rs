//! On-policy serving (PPO): the replay as a FIFO of fresh complete
//! episodes. An episode is queued when its final-observation frame is
//! stored and its steps link back to its first step; the server takes N
//! queued episodes per batch, each served once (the learner's epochs are
//! the only reuse), oldest first, and drops — counting them — episodes
//! acted by a snapshot more than `learner.max_policy_lag` versions behind
//! the learner's newest, and episodes evicted before they were served.
//! Each is written as one window from its first step (its steps, the final
//! observation, zero padding), so training starts the memory exactly where
//! acting did.

use crate::store::SequenceStore;
use proto::wire::flags;
use std::collections::VecDeque;

const NONE: u32 = u32::MAX;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Queued {
    start: usize,
    generation: u64,
    /// Oldest policy version that acted in the episode.
    version: u64,
}

/// Counts of what the queue did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueueCounts {
    pub queued: u64,
    pub served: u64,
    /// Acted by a snapshot older than the lag allows.
    pub stale: u64,
    /// Overwritten in the ring before it was served.
    pub evicted: u64,
    /// Longer than a window holds, or not stored whole (a gap).
    pub unusable: u64,
}

#[derive(Debug, Clone, Default)]
pub struct EpisodeQueue {
    queue: VecDeque<Queued>,
    pub counts: QueueCounts,
}

impl EpisodeQueue {
    pub fn new() -> EpisodeQueue {
        EpisodeQueue::default()
    }

    /// Episodes waiting.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Looks at the newest stored transition: when it is the final
    /// observation of an episode of at most `max_steps` steps stored whole,
    /// queues that episode.
    pub fn on_insert(&mut self, store: &SequenceStore, max_steps: usize) {
        let slot = store.slot_of_age(store.len() - 1);
        if store.flags[slot] & flags::FINAL_OBS == 0 {
            return;
        }
        let mut cur = store.prev[slot];
        let mut steps = 0;
        let mut version = u64::MAX;
        while cur != NONE && steps <= max_steps {
            let c = cur as usize;
            steps += 1;
            version = version.min(store.policy_version[c]);
            if store.flags[c] & flags::FIRST != 0 {
                if steps <= max_steps {
                    self.queue.push_back(Queued { start: c, generation: store.generation[c], version });
                    self.counts.queued += 1;
                } else {
                    self.counts.unusable += 1;
                }
                return;
            }
            cur = store.prev[c];
        }
        self.counts.unusable += 1;
    }

    /// The first slots of the `n` oldest queued episodes acted by version
    /// `min_version` or newer, removed from the queue; older and evicted
    /// ones on the way are dropped and counted. `None` (nothing removed
    /// but the dropped) until `n` fresh episodes are queued.
    pub fn take(&mut self, store: &SequenceStore, n: usize, min_version: u64) -> Option<Vec<usize>> {
        self.queue.retain(|q| {
            if store.generation[q.start] != q.generation || store.flags[q.start] & flags::FIRST == 0 {
                self.counts.evicted += 1;
                false
            } else if q.version < min_version {
                self.counts.stale += 1;
                false
            } else {
                true
            }
        });
        if self.queue.len() < n {
            return None;
        }
        self.counts.served += n as u64;
        Some(self.queue.drain(..n).map(|q| q.start).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::header;
    use crate::store::Dims;

    fn insert(s: &mut SequenceStore, q: &mut EpisodeQueue, actor: u32, ep: u64, step: u64, len: u64, version: u64) {
        let mut h = header(actor, 0, ep, step, len);
        h.policy_version = version;
        s.insert(&h, &[actor as f32, ep as f32, step as f32], &[0.0]);
        q.on_insert(s, 10);
    }

    /// An episode of `len` steps (steps 0..len, then the final obs as step len).
    fn episode(s: &mut SequenceStore, q: &mut EpisodeQueue, actor: u32, ep: u64, len: u64, version: u64) {
        for step in 0..=len {
            insert(s, q, actor, ep, step, len, version);
        }
    }

    #[test]
    fn complete_episodes_are_served_once_oldest_first() {
        let mut s = SequenceStore::new(200, Dims { obs: 3, act: 1 });
        let mut q = EpisodeQueue::new();
        // Two interleaved streams, then a third episode.
        for step in 0..=3 {
            insert(&mut s, &mut q, 0, 0, step, 3, 1);
            insert(&mut s, &mut q, 1, 0, step, 3, 1);
        }
        assert_eq!(q.len(), 2);
        episode(&mut s, &mut q, 0, 1, 4, 2);
        let first = q.take(&s, 2, 0).unwrap();
        assert_eq!(first, vec![0, 1], "actor 0's and actor 1's first episodes, oldest first");
        assert!(q.take(&s, 2, 0).is_none(), "one left: not enough for a batch");
        assert_eq!(q.take(&s, 1, 0).unwrap().len(), 1);
        assert!(q.is_empty());
        assert_eq!(q.counts.served, 3);
    }

    #[test]
    fn stale_evicted_long_and_broken_episodes_are_dropped_and_counted() {
        let mut s = SequenceStore::new(30, Dims { obs: 3, act: 1 });
        let mut q = EpisodeQueue::new();
        episode(&mut s, &mut q, 0, 0, 4, 3); // version 3
        episode(&mut s, &mut q, 0, 1, 4, 7); // version 7
        assert_eq!(q.take(&s, 1, 5).unwrap().len(), 1, "the version-7 episode");
        assert_eq!(q.counts.stale, 1);
        // Longer than the window's 10 steps.
        episode(&mut s, &mut q, 1, 0, 12, 9);
        assert_eq!(q.counts.unusable, 1);
        // A gap: step 2 missing.
        for step in [0, 1, 3, 4] {
            insert(&mut s, &mut q, 2, 0, step, 4, 9);
        }
        assert_eq!(q.counts.unusable, 2);
        // Queued, then overwritten by 30 more transitions before it is served.
        episode(&mut s, &mut q, 3, 0, 4, 9);
        assert_eq!(q.len(), 1);
        for ep in 0..6 {
            episode(&mut s, &mut q, 4, 10 + ep, 4, 9);
        }
        let before = q.counts.evicted;
        q.take(&s, 100, 0);
        assert!(q.counts.evicted > before, "{:?}", q.counts);
    }
}
