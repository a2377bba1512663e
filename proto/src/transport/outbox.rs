//! An actor's sent frames, kept until the replay acknowledges them as
//! durable: after a replay restart the new replay's marks say how far it
//! has them, and everything after is sent again, in order, with its
//! original sequence number (the replay drops what it already has).

use crate::wire::FrameHeader;
use std::collections::VecDeque;

/// One sent frame: its header (with its sequence number) and payload.
#[derive(Debug, Clone)]
pub struct Kept {
    pub header: FrameHeader,
    pub data: Vec<f32>,
}

impl Kept {
    fn bytes(&self) -> usize {
        std::mem::size_of::<FrameHeader>() + 4 * self.data.len()
    }
}

/// Frames sent and not yet acknowledged, oldest first, bounded in bytes.
#[derive(Debug)]
pub struct Outbox {
    frames: VecDeque<Kept>,
    bytes: usize,
    limit: usize,
    /// `frames[resend..]` are still to be sent to the current replay.
    resend: usize,
    /// Payload buffers of released frames, for the next frames (no
    /// allocation per frame in the steady state).
    spare: Vec<Vec<f32>>,
}

impl Outbox {
    /// An outbox holding up to `limit` bytes (one frame always fits).
    pub fn new(limit: usize) -> Outbox {
        Outbox { frames: VecDeque::new(), bytes: 0, limit, resend: 0, spare: Vec::new() }
    }

    /// True when a frame of `floats` floats may be sent now: it fits beside
    /// what is kept (or nothing is kept), and no resend is pending.
    pub fn has_room(&self, floats: usize) -> bool {
        self.resend == self.frames.len() && (self.frames.is_empty() || self.bytes + std::mem::size_of::<FrameHeader>() + 4 * floats <= self.limit)
    }

    /// Records a frame just delivered (in sequence order).
    pub fn push(&mut self, header: FrameHeader, data: Vec<f32>) {
        debug_assert!(self.frames.back().is_none_or(|k| k.header.seq < header.seq), "frames are kept in sequence order");
        let k = Kept { header, data };
        self.bytes += k.bytes();
        self.frames.push_back(k);
        self.resend = self.frames.len();
    }

    /// Forgets the frames below `mark` (the replay holds them durably).
    pub fn release(&mut self, mark: u64) {
        while self.frames.front().is_some_and(|k| k.header.seq < mark) {
            let k = self.frames.pop_front().expect("checked");
            self.bytes -= k.bytes();
            self.resend = self.resend.saturating_sub(1);
            if self.spare.len() < 64 {
                let mut d = k.data;
                d.clear();
                self.spare.push(d);
            }
        }
    }

    /// An empty buffer for the next frame's payload (a released one when
    /// there is one).
    pub fn buffer(&mut self, capacity: usize) -> Vec<f32> {
        self.spare.pop().unwrap_or_else(|| Vec::with_capacity(capacity))
    }

    /// A new replay: every kept frame is to be sent again.
    pub fn rewind(&mut self) {
        self.resend = 0;
    }

    /// Sends again from the first kept frame numbered `seq` or later.
    pub fn rewind_to(&mut self, seq: u64) {
        self.resend = self.frames.iter().position(|k| k.header.seq >= seq).unwrap_or(self.frames.len());
    }

    /// The next frame to send again, if any.
    pub fn next_resend(&self) -> Option<&Kept> {
        self.frames.get(self.resend)
    }

    /// The frame [`Self::next_resend`] gave was delivered.
    pub fn resent(&mut self) {
        self.resend = (self.resend + 1).min(self.frames.len());
    }

    /// The sequence number of the oldest frame kept.
    pub fn oldest(&self) -> Option<u64> {
        self.frames.front().map(|k| k.header.seq)
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Bytes kept (headers and payloads).
    pub fn bytes(&self) -> usize {
        self.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u64) -> (FrameHeader, Vec<f32>) {
        (FrameHeader { seq, ..Default::default() }, vec![seq as f32; 6])
    }

    #[test]
    fn keeps_until_released_and_resends_from_the_oldest_after_a_rewind() {
        let per = std::mem::size_of::<FrameHeader>() + 24;
        let mut o = Outbox::new(3 * per);
        for s in 0..3 {
            assert!(o.has_room(6));
            let (h, d) = frame(s);
            o.push(h, d);
        }
        assert!(!o.has_room(6), "the byte bound holds");
        assert_eq!(o.bytes(), 3 * per);
        o.release(1);
        assert_eq!(o.len(), 2);
        assert!(o.has_room(6));
        assert!(o.next_resend().is_none());
        o.rewind();
        assert!(!o.has_room(6), "no new frame before the resends");
        let mut again = Vec::new();
        while let Some(k) = o.next_resend() {
            again.push(k.header.seq);
            o.resent();
        }
        assert_eq!(again, [1, 2]);
        // A release during a resend keeps the cursor on the same frame.
        o.rewind();
        o.resent();
        o.release(2);
        assert_eq!(o.next_resend().map(|k| k.header.seq), Some(2));
        o.resent();
        let (h, d) = frame(3);
        o.push(h, d);
        o.rewind_to(3);
        assert_eq!(o.next_resend().map(|k| k.header.seq), Some(3), "frames the replay took are not sent again");
        o.rewind_to(9);
        assert!(o.next_resend().is_none());
        o.release(u64::MAX);
        assert!(o.is_empty() && o.bytes() == 0);
    }

    #[test]
    fn one_frame_always_fits() {
        let mut o = Outbox::new(1);
        assert!(o.has_room(1000));
        let (h, d) = frame(0);
        o.push(h, d);
        assert!(!o.has_room(1));
    }
}
