//! The replay's receipts: which frames of which sender it has taken, which
//! it acknowledges, and what it drops. Pure logic (no shared memory), so the
//! rules are tested, and fuzzed, alone.
//!
//! - A frame addressed to another replay instance (sent before this replay
//!   started, or before its sender saw it) is dropped as stale: its sender
//!   sends it again once it reads this instance's board.
//! - A frame below the sender's next expected sequence number is a
//!   duplicate (a resend of something already taken) and is dropped.
//! - A frame above it follows a gap (frames lost on the way: a link tunnel
//!   over a network can drop some) and is dropped too, counted: the replay
//!   takes each sender's frames in order only, and the sender, whose
//!   acknowledgement then stops moving, sends again from it.
//! - The board says, per actor id, how far each sender is acknowledged:
//!   as soon as taken, or (for a replay that persists) as far as the owner
//!   says it has made durable ([`Receipts::acknowledge`]).

use crate::wire::FrameHeader;

/// Rejected frames remembered per actor id until acknowledged.
const MAX_SETTLED: usize = 1 << 20;

/// How far a sender's frames are taken or acknowledged: all frames of
/// `sender` with a sequence number below `next`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Mark {
    pub sender: u64,
    pub next: u64,
}

/// What to do with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    Take,
    Duplicate,
    Stale,
    /// After frames that never arrived: dropped until they are resent.
    Gap,
}

/// Per actor id: taken and acknowledged marks, and the drop counters.
#[derive(Debug)]
pub struct Receipts {
    instance: u32,
    taken: Vec<Mark>,
    acked: Vec<Mark>,
    /// Frames that left nothing to store, per actor id: (sender, seq),
    /// oldest first.
    settled: Vec<std::collections::VecDeque<(u64, u64)>>,
    /// Acknowledged only as far as [`Self::acknowledge`] says.
    explicit: bool,
    pub gaps: u64,
    /// Frames that never arrived and that their sender no longer keeps.
    pub lost: u64,
    pub duplicates: u64,
    pub stale: u64,
    /// The board changed since it was last published.
    pub dirty: bool,
}

impl Receipts {
    /// Receipts of a replay `instance` for `actors` actor ids that
    /// acknowledge frames once taken.
    pub fn taken_is_acked(instance: u32, actors: usize) -> Receipts {
        Receipts::new(instance, actors, false, &[])
    }

    /// Receipts that acknowledge only what the owner makes durable,
    /// starting from the marks `restored` from disk (per actor id).
    pub fn durable(instance: u32, actors: usize, restored: &[Mark]) -> Receipts {
        Receipts::new(instance, actors, true, restored)
    }

    fn new(instance: u32, actors: usize, explicit: bool, restored: &[Mark]) -> Receipts {
        let mut taken = vec![Mark::default(); actors];
        for (t, r) in taken.iter_mut().zip(restored) {
            *t = *r;
        }
        Receipts { instance, acked: taken.clone(), taken, settled: vec![Default::default(); actors], explicit, gaps: 0, lost: 0, duplicates: 0, stale: 0, dirty: true }
    }

    pub fn instance(&self) -> u32 {
        self.instance
    }

    /// Decides on a frame whose actor id is in range (checked before).
    pub fn admit(&mut self, h: &FrameHeader) -> Admit {
        if h.replay != self.instance {
            self.stale += 1;
            // Republish: its sender may hold an older board than this one.
            self.dirty = true;
            return Admit::Stale;
        }
        let a = h.actor as usize;
        let t = &mut self.taken[a];
        if t.sender == h.sender {
            if h.seq < t.next {
                self.duplicates += 1;
                return Admit::Duplicate;
            }
            // What the sender no longer keeps will never come: count it
            // lost once and go on from the oldest frame it does keep.
            if h.kept_from > t.next && h.kept_from <= h.seq {
                self.lost += h.kept_from - t.next;
                t.next = h.kept_from;
            }
            if h.seq > t.next {
                self.gaps += 1;
                return Admit::Gap;
            }
        }
        *t = Mark { sender: h.sender, next: h.seq.saturating_add(1) };
        if !self.explicit {
            self.acked[a] = *t;
        }
        // The board shows what is taken too: a sender resends only what
        // the replay never took.
        self.dirty = true;
        Admit::Take
    }

    /// A taken frame left nothing to store (every record rejected): it is
    /// acknowledged once everything before it is.
    pub fn settle(&mut self, actor: u32, sender: u64, seq: u64) {
        if self.explicit {
            let q = &mut self.settled[actor as usize];
            if q.back().is_some_and(|&(s, _)| s != sender) {
                // A new sender: the old one's frames are no longer acknowledged.
                q.clear();
            }
            if q.len() < MAX_SETTLED {
                q.push_back((sender, seq));
            }
            let now = self.acked.clone();
            self.acknowledge(&now);
        }
    }

    /// The owner's durable marks (per actor id; missing ids keep theirs).
    /// Within the newest sender of an actor id, acknowledgements only grow.
    pub fn acknowledge(&mut self, marks: &[Mark]) {
        for a in 0..self.acked.len() {
            let (cur, newest) = (self.acked[a], self.taken[a].sender);
            let mut m = marks.get(a).copied().unwrap_or(cur);
            while let Some(&(s, q)) = self.settled[a].front() {
                let before_done = if m.sender == s { m.next >= q } else { q == 0 };
                if !before_done {
                    break;
                }
                m = Mark { sender: s, next: if m.sender == s { m.next.max(q.saturating_add(1)) } else { q.saturating_add(1) } };
                self.settled[a].pop_front();
            }
            if cur.sender == newest && (m.sender != newest || m.next < cur.next) {
                m = cur;
            }
            if self.acked[a] != m {
                self.acked[a] = m;
                self.dirty = true;
            }
        }
    }

    /// The marks to publish, per actor id.
    pub fn board(&self) -> &[Mark] {
        &self.acked
    }

    /// Per actor id: how far frames are taken (at or beyond the board's
    /// acknowledged mark); what lies beyond it never arrived or is on its way.
    pub fn taken(&self) -> &[Mark] {
        &self.taken
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(actor: u32, sender: u64, seq: u64, replay: u32) -> FrameHeader {
        FrameHeader { actor, sender, seq, replay, ..Default::default() }
    }

    #[test]
    fn takes_in_order_drops_duplicates_and_stale_frames_and_counts_gaps() {
        let mut r = Receipts::taken_is_acked(7, 2);
        assert_eq!(r.admit(&h(0, 9, 0, 7)), Admit::Take);
        assert_eq!(r.admit(&h(0, 9, 1, 7)), Admit::Take);
        assert_eq!(r.admit(&h(0, 9, 1, 7)), Admit::Duplicate);
        assert_eq!(r.admit(&h(0, 9, 5, 3)), Admit::Stale, "addressed to another replay");
        assert_eq!(r.admit(&h(0, 9, 4, 7)), Admit::Gap, "2 and 3 never came: 4 waits for them");
        assert_eq!(r.admit(&h(0, 9, 5, 7)), Admit::Gap);
        assert_eq!(r.gaps, 2);
        assert_eq!(r.board()[0], Mark { sender: 9, next: 2 }, "a gap moves nothing");
        for seq in 2..5 {
            assert_eq!(r.admit(&h(0, 9, seq, 7)), Admit::Take, "the resend fills it in order");
        }
        assert_eq!((r.duplicates, r.stale), (1, 1));
        assert_eq!(r.board()[0], Mark { sender: 9, next: 5 });
        assert_eq!(r.taken()[0], Mark { sender: 9, next: 5 });
        // A restarted actor (new sender) starts its own count, anywhere.
        assert_eq!(r.admit(&h(0, 10, 3, 7)), Admit::Take);
        assert_eq!(r.board()[0], Mark { sender: 10, next: 4 });
        assert_eq!(r.gaps, 2);
        // Frames the sender no longer keeps are lost, counted once; the
        // stream goes on from its oldest kept frame.
        let lossy = |seq, kept_from| FrameHeader { kept_from, ..h(1, 4, seq, 7) };
        assert_eq!(r.admit(&lossy(0, 0)), Admit::Take);
        assert_eq!(r.admit(&lossy(9, 6)), Admit::Gap, "6..9 are kept: wait for them");
        assert_eq!(r.lost, 5, "1..6 are gone");
        assert_eq!(r.admit(&lossy(6, 6)), Admit::Take);
        assert_eq!((r.lost, r.taken()[1].next), (5, 7));
    }

    #[test]
    fn durable_receipts_acknowledge_what_the_owner_says_and_resume_from_restored_marks() {
        let restored = [Mark { sender: 9, next: 3 }];
        let mut r = Receipts::durable(8, 2, &restored);
        assert_eq!(r.board()[0], restored[0], "the restored marks are published at once");
        assert_eq!(r.admit(&h(0, 9, 2, 8)), Admit::Duplicate, "below the restored mark");
        assert_eq!(r.admit(&h(0, 9, 3, 8)), Admit::Take);
        assert_eq!(r.admit(&h(0, 9, 4, 8)), Admit::Take);
        assert_eq!(r.board()[0], restored[0], "taken is not acknowledged");
        r.acknowledge(&[Mark { sender: 9, next: 4 }]);
        assert_eq!(r.board()[0].next, 4);
        // Frame 5 is rejected whole: acknowledged once 4 is.
        assert_eq!(r.admit(&h(0, 9, 5, 8)), Admit::Take);
        r.settle(0, 9, 5);
        assert_eq!(r.board()[0].next, 4);
        r.acknowledge(&[Mark { sender: 9, next: 5 }]);
        assert_eq!(r.board()[0].next, 6);
        // Two rejected in a row behind an unsynced one: both follow it.
        for seq in 6..9 {
            assert_eq!(r.admit(&h(0, 9, seq, 8)), Admit::Take);
        }
        r.settle(0, 9, 7);
        r.settle(0, 9, 8);
        assert_eq!(r.board()[0].next, 6);
        r.acknowledge(&[Mark { sender: 9, next: 7 }]);
        assert_eq!(r.board()[0].next, 9, "7 and 8 settle once 6 is stored");
        // A sequence number at the end of the range does not overflow (it
        // follows a gap); nor does the frame before it, once taken.
        assert_eq!(r.admit(&h(0, 9, u64::MAX, 8)), Admit::Gap);
        assert_eq!(r.admit(&h(0, 9, 9, 8)), Admit::Take);
        assert_eq!(r.taken()[0].next, 10, "the durable owner's taken mark moves on its own");
        // A new sender's first frame rejected: acknowledged at once.
        assert_eq!(r.admit(&h(1, 11, 0, 8)), Admit::Take);
        r.settle(1, 11, 0);
        assert_eq!(r.board()[1], Mark { sender: 11, next: 1 });
        // The owner, behind on that sender, does not take it back.
        r.acknowledge(&[Mark { sender: 9, next: 6 }, Mark::default()]);
        assert_eq!(r.board()[1], Mark { sender: 11, next: 1 });
        r.acknowledge(&[Mark { sender: 9, next: 5 }]);
        assert_eq!(r.board()[0].next, 9, "never back within one sender");
    }
}
