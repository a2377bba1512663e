//! The sequence store: a structure-of-arrays ring buffer of transitions with
//! FIFO eviction, each slot linked to the previous and next step of its
//! (actor, env) stream so windows of consecutive steps can be read back
//! although streams interleave in the ring.
//!
//! A stream's steps link only within one episode of one sender instance, so
//! a window never mixes streams or episodes: past an episode's end (or a
//! gap) its steps are masked.

use proto::wire::{flags, TransitionHeader};
use std::collections::HashMap;

const NONE: u32 = u32::MAX;

/// Observation and action sizes of every stored transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Dims {
    pub obs: usize,
    pub act: usize,
}

/// Where the last step of a stream went, to link the next one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct StreamTail {
    pub actor: u32,
    pub env: u32,
    pub slot: u32,
    /// `written` counter of that slot when it was written (detects reuse).
    pub generation: u64,
    pub sender: u64,
    pub episode: u64,
    pub step: u64,
    pub inserted: u64,
}

/// One complete episode: the slots of its steps in order, and the slot of
/// the frame with its final observation when that is stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeSlots {
    pub steps: Vec<usize>,
    pub final_obs: Option<usize>,
}

/// The ring buffer. Fields are public to the crate for sampling and
/// checkpoints; use the methods from outside.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceStore {
    pub(crate) dims: Dims,
    pub(crate) capacity: usize,
    pub(crate) obs: Vec<f32>,
    pub(crate) action: Vec<f32>,
    /// Floats of acting state per transition (0 = none stored).
    pub(crate) state_dim: usize,
    /// The acting policy's recurrent state before each step.
    pub(crate) state: Vec<f32>,
    pub(crate) reward: Vec<f32>,
    /// The behaviour policy's log pi(a|o) as sent (0 where not sampled).
    pub(crate) log_prob: Vec<f32>,
    pub(crate) flags: Vec<u32>,
    pub(crate) policy_version: Vec<u64>,
    /// Value of `written` when the slot was last written.
    pub(crate) generation: Vec<u64>,
    pub(crate) next: Vec<u32>,
    pub(crate) prev: Vec<u32>,
    /// Total transitions ever written; the next slot is `written % capacity`.
    pub(crate) written: u64,
    pub(crate) tails: Vec<StreamTail>,
    pub(crate) stream_of: HashMap<(u32, u32), usize>,
    /// Steps that did not continue their stream's last step (lost or reordered frames).
    pub(crate) breaks: u64,
    /// Transitions inserted before the checkpoint this store was restored from, beyond those re-inserted.
    pub(crate) written_before_restore: u64,
    /// Stored slots flagged as an episode's first step.
    pub(crate) first_steps: usize,
}

impl SequenceStore {
    /// An empty store of `capacity` transitions.
    pub fn new(capacity: usize, dims: Dims) -> SequenceStore {
        Self::with_state(capacity, dims, 0)
    }

    /// An empty store of `capacity` transitions that also keeps
    /// `state_dim` floats of acting state per transition.
    pub fn with_state(capacity: usize, dims: Dims, state_dim: usize) -> SequenceStore {
        assert!(capacity > 0 && capacity < NONE as usize, "capacity must be in 1..2^32-1");
        SequenceStore {
            dims,
            capacity,
            obs: vec![0.0; capacity * dims.obs],
            action: vec![0.0; capacity * dims.act],
            state_dim,
            state: vec![0.0; capacity * state_dim],
            reward: vec![0.0; capacity],
            log_prob: vec![0.0; capacity],
            flags: vec![0; capacity],
            policy_version: vec![0; capacity],
            generation: vec![0; capacity],
            next: vec![NONE; capacity],
            prev: vec![NONE; capacity],
            written: 0,
            tails: Vec::new(),
            stream_of: HashMap::new(),
            breaks: 0,
            written_before_restore: 0,
            first_steps: 0,
        }
    }

    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Floats of acting state per transition (0 = none).
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// The same transitions keeping `state_dim` floats of acting state:
    /// the stored states when the widths agree, else zeros (a run that
    /// switched `learner.initial_state`, or a dataset).
    pub fn into_state_dim(mut self, state_dim: usize) -> SequenceStore {
        if state_dim != self.state_dim {
            self.state = vec![0.0; self.capacity * state_dim];
            self.state_dim = state_dim;
        }
        self
    }

    /// Acting state stored with `slot` (empty without stored states).
    pub fn state_at(&self, slot: usize) -> &[f32] {
        &self.state[slot * self.state_dim..(slot + 1) * self.state_dim]
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Transitions stored now.
    pub fn len(&self) -> usize {
        (self.written as usize).min(self.capacity)
    }

    pub fn is_empty(&self) -> bool {
        self.written == 0
    }

    /// Transitions ever inserted (across restores).
    pub fn inserted(&self) -> u64 {
        self.written_before_restore + self.written
    }

    /// Steps that did not continue their stream (gaps, restarts mid-episode).
    pub fn breaks(&self) -> u64 {
        self.breaks
    }

    /// Bytes held by the arrays (the store's memory, less a few words).
    pub fn memory_bytes(&self) -> usize {
        self.capacity * Self::bytes_per_transition(self.dims, self.state_dim)
    }

    /// Bytes of storage one transition takes.
    pub fn bytes_per_transition(dims: Dims, state_dim: usize) -> usize {
        4 * (dims.obs + dims.act + state_dim) + 4 + 4 + 4 + 8 + 8 + 4 + 4
    }

    /// The streams seen, with their insert counts.
    pub fn streams(&self) -> &[StreamTail] {
        &self.tails
    }

    /// Ring position of the i-th oldest stored transition.
    pub(crate) fn slot_of_age(&self, i: usize) -> usize {
        let oldest = self.written.saturating_sub(self.capacity as u64);
        ((oldest + i as u64) % self.capacity as u64) as usize
    }

    /// Stores one validated transition (dims must match; the replay's
    /// receiver has checked the frame).
    pub fn insert(&mut self, h: &TransitionHeader, obs: &[f32], action: &[f32]) {
        self.insert_with_state(h, obs, action, &[]);
    }

    /// [`Self::insert`] with the acting state before the step (`state_dim`
    /// floats; empty stores zeros).
    pub fn insert_with_state(&mut self, h: &TransitionHeader, obs: &[f32], action: &[f32], state: &[f32]) {
        debug_assert_eq!(obs.len(), self.dims.obs);
        debug_assert_eq!(action.len(), self.dims.act);
        debug_assert!(state.is_empty() || state.len() == self.state_dim);
        let slot = (self.written % self.capacity as u64) as usize;
        self.evict(slot);
        self.count_first(h.flags);
        let d = self.dims;
        let sd = self.state_dim;
        let st = &mut self.state[slot * sd..(slot + 1) * sd];
        if state.len() == sd {
            st.copy_from_slice(state);
        } else {
            st.fill(0.0);
        }
        self.obs[slot * d.obs..(slot + 1) * d.obs].copy_from_slice(obs);
        let a = &mut self.action[slot * d.act..(slot + 1) * d.act];
        if h.flags & flags::FINAL_OBS == 0 {
            a.copy_from_slice(action);
        } else {
            a.fill(0.0);
        }
        self.reward[slot] = if h.flags & flags::FINAL_OBS == 0 { h.reward } else { 0.0 };
        self.log_prob[slot] = if h.flags & flags::FINAL_OBS == 0 { h.log_prob } else { 0.0 };
        self.flags[slot] = h.flags;
        self.policy_version[slot] = h.policy_version;
        self.generation[slot] = self.written;
        self.link(slot, h);
        self.written += 1;
    }

    /// Counts a slot written with `flags` among the episodes' first steps.
    fn count_first(&mut self, flags: u32) {
        self.first_steps += (flags & flags::FIRST != 0) as usize;
    }

    /// Stored slots that are an episode's first step (where windows of
    /// whole episodes start).
    pub fn first_steps(&self) -> usize {
        self.first_steps
    }

    /// Frees `slot` for reuse: its successor loses its back link.
    fn evict(&mut self, slot: usize) {
        if self.written < self.capacity as u64 {
            return;
        }
        self.first_steps -= (self.flags[slot] & flags::FIRST != 0) as usize;
        let n = self.next[slot];
        if n != NONE {
            self.prev[n as usize] = NONE;
        }
        self.next[slot] = NONE;
        self.prev[slot] = NONE;
    }

    /// Links `slot` after its stream's last step when it continues it.
    fn link(&mut self, slot: usize, h: &TransitionHeader) {
        let key = (h.actor, h.env);
        let idx = match self.stream_of.get(&key) {
            Some(&i) => i,
            None => {
                self.tails.push(StreamTail { actor: h.actor, env: h.env, slot: NONE, ..Default::default() });
                self.stream_of.insert(key, self.tails.len() - 1);
                self.tails.len() - 1
            }
        };
        let t = self.tails[idx];
        let tail_alive = t.slot != NONE && self.generation[t.slot as usize] == t.generation;
        let same_episode = t.sender == h.sender && t.episode == h.episode;
        let tail_open = tail_alive && self.flags[t.slot as usize] & flags::FINAL_OBS == 0;
        if tail_open && same_episode && t.step.checked_add(1) == Some(h.step) {
            self.next[t.slot as usize] = slot as u32;
            self.prev[slot] = t.slot;
            let last = &mut self.flags[t.slot as usize];
            if h.flags & flags::FINAL_OBS != 0 && *last & (flags::TERMINATED | flags::TRUNCATED) == 0 {
                // An episode cut short (a hardware driver's failed step is
                // no transition): its last real step ends it, truncated.
                *last |= flags::TRUNCATED;
            }
        } else if h.flags & flags::FIRST == 0 && t.slot != NONE {
            // A mid-episode step that does not continue the tail.
            self.breaks += 1;
        }
        self.tails[idx] = StreamTail {
            slot: slot as u32,
            generation: self.written,
            sender: h.sender,
            episode: h.episode,
            step: h.step,
            inserted: t.inserted + 1,
            ..t
        };
    }

    /// Age (0 = oldest stored) of a stored slot.
    pub(crate) fn age_of(&self, slot: usize) -> usize {
        let oldest = self.slot_of_age(0);
        (slot + self.capacity - oldest) % self.capacity
    }

    /// Age of the slot following `slot` in its stream, if any.
    pub(crate) fn next_age(&self, slot: usize) -> Option<usize> {
        match self.next[slot] {
            NONE => None,
            n => Some(self.age_of(n as usize)),
        }
    }

    /// The stream tails with `slot` given as an age (`u32::MAX` when the
    /// tail's slot is no longer stored).
    pub(crate) fn tails_by_age(&self) -> Vec<StreamTail> {
        self.tails
            .iter()
            .map(|t| {
                let alive = t.slot != NONE && self.generation[t.slot as usize] == t.generation;
                StreamTail { slot: if alive { self.age_of(t.slot as usize) as u32 } else { NONE }, ..*t }
            })
            .collect()
    }

    /// Appends a slot read back from a checkpoint (oldest first) without
    /// linking; [`Self::finish_restore`] links them.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn push_restored(&mut self, obs: &[f32], action: &[f32], state: &[f32], reward: f32, log_prob: f32, flags: u32, policy_version: u64) {
        let slot = (self.written % self.capacity as u64) as usize;
        assert!(self.written < self.capacity as u64, "restore into a store that is too small");
        let d = self.dims;
        let sd = self.state_dim;
        self.state[slot * sd..(slot + 1) * sd].copy_from_slice(state);
        self.obs[slot * d.obs..(slot + 1) * d.obs].copy_from_slice(obs);
        self.action[slot * d.act..(slot + 1) * d.act].copy_from_slice(action);
        self.reward[slot] = reward;
        self.log_prob[slot] = log_prob;
        self.flags[slot] = flags;
        self.count_first(flags);
        self.policy_version[slot] = policy_version;
        self.generation[slot] = self.written;
        self.written += 1;
    }

    /// Links restored slots (`next_ages[i]`: age of slot i's successor in
    /// the original store, `skip` ages dropped), restores tails and counters.
    pub(crate) fn finish_restore(&mut self, next_ages: &[Option<usize>], skip: usize, tails: &[StreamTail], written: u64, breaks: u64) {
        for (i, n) in next_ages.iter().enumerate() {
            if let Some(n) = n.and_then(|n| n.checked_sub(skip)) {
                // A successor is newer and has one predecessor: links of a
                // damaged or hostile file that point back (a cycle would
                // make episode walks loop forever) or join are dropped.
                if n < self.len() && n > i && self.prev[n] == NONE {
                    self.next[i] = n as u32;
                    self.prev[n] = i as u32;
                }
            }
        }
        for t in tails {
            let slot = if t.slot == NONE { None } else { (t.slot as usize).checked_sub(skip) };
            let (slot, generation) = match slot {
                Some(s) if s < self.len() => (s as u32, s as u64),
                _ => (NONE, 0),
            };
            self.tails.push(StreamTail { slot, generation, ..*t });
            self.stream_of.insert((t.actor, t.env), self.tails.len() - 1);
        }
        self.written_before_restore = written.saturating_sub(self.written);
        self.breaks = breaks;
    }

    /// True when a window may start at `slot`: a training step (not a
    /// final-observation frame) that can be trained on now
    /// ([`SequenceStore::trainable`]).
    pub(crate) fn is_start(&self, slot: usize) -> bool {
        self.flags[slot] & flags::FINAL_OBS == 0 && self.trainable(slot)
    }

    /// A stored step has what its critic target needs: it terminated (no
    /// bootstrap), or its next frame — o_{t+1}, or the final observation
    /// after a truncation — is stored. The newest step of a live stream is
    /// not trainable until its successor arrives (else the target would
    /// bootstrap from the zero padding after it).
    pub(crate) fn trainable(&self, slot: usize) -> bool {
        self.next[slot] != NONE || self.flags[slot] & flags::TERMINATED != 0
    }

    /// Per-dimension mean and standard deviation of the stored
    /// observations (final observations included), in f64 sums.
    pub fn obs_mean_std(&self) -> (Vec<f32>, Vec<f32>) {
        let (d, n) = (self.dims.obs, self.len().max(1) as f64);
        let (mut sum, mut sq) = (vec![0f64; d], vec![0f64; d]);
        // The stored slots are the first len() (any order will do).
        for o in self.obs[..self.len() * d].chunks_exact(d) {
            for (k, x) in o.iter().enumerate() {
                sum[k] += *x as f64;
                sq[k] += (*x as f64) * (*x as f64);
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let std = sq.iter().zip(&mean).map(|(q, m)| ((q / n - m * m).max(0.0)).sqrt() as f32).collect();
        (mean.into_iter().map(|m| m as f32).collect(), std)
    }

    /// The complete episodes stored (first step to its terminated or
    /// truncated step), oldest first, as slots.
    pub fn episodes(&self) -> Vec<EpisodeSlots> {
        let mut out = Vec::new();
        for i in 0..self.len() {
            let mut cur = self.slot_of_age(i);
            if self.flags[cur] & flags::FIRST == 0 || self.flags[cur] & flags::FINAL_OBS != 0 {
                continue;
            }
            let mut steps = Vec::new();
            loop {
                steps.push(cur);
                if self.flags[cur] & (flags::TERMINATED | flags::TRUNCATED) != 0 {
                    let final_obs = match self.next[cur] {
                        NONE => None,
                        n if self.flags[n as usize] & flags::FINAL_OBS != 0 => Some(n as usize),
                        _ => None,
                    };
                    out.push(EpisodeSlots { steps, final_obs });
                    break;
                }
                match self.next[cur] {
                    NONE => break,
                    n if self.flags[n as usize] & flags::FINAL_OBS != 0 => break,
                    n => cur = n as usize,
                }
            }
        }
        out
    }

    /// Returns of the complete episodes stored, oldest first.
    pub fn episode_returns(&self) -> Vec<f64> {
        self.episodes().iter().map(|e| e.steps.iter().map(|&s| self.reward[s] as f64).sum()).collect()
    }

    /// Observation stored in `slot`.
    pub fn obs_at(&self, slot: usize) -> &[f32] {
        &self.obs[slot * self.dims.obs..(slot + 1) * self.dims.obs]
    }

    /// Action stored in `slot` (zeros for a final-observation frame).
    pub fn action_at(&self, slot: usize) -> &[f32] {
        &self.action[slot * self.dims.act..(slot + 1) * self.dims.act]
    }

    /// Reward r_{t+1}, flags and policy version stored in `slot`.
    pub fn step_at(&self, slot: usize) -> (f32, u32, u64) {
        (self.reward[slot], self.flags[slot], self.policy_version[slot])
    }

    /// Number of slots a window may start at.
    pub fn valid_starts(&self) -> usize {
        (0..self.len()).filter(|&i| self.is_start(self.slot_of_age(i))).count()
    }
}

/// MemAvailable of /proc/meminfo in bytes (None where unreadable).
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    line.split_whitespace().nth(1)?.parse::<u64>().ok().map(|kb| kb.saturating_mul(1024))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A header for step `step` of `episode` of stream (actor, env); the
    /// last step of an episode of `len` steps is truncated.
    pub fn header(actor: u32, env: u32, episode: u64, step: u64, len: u64) -> TransitionHeader {
        let mut f = 0;
        if step == 0 {
            f |= flags::FIRST;
        }
        if step + 1 == len {
            f |= flags::TRUNCATED;
        }
        if step == len {
            f = flags::FINAL_OBS;
        }
        TransitionHeader { actor, env, episode, step, sender: 1 + actor as u64, reward: step as f32, flags: f, ..Default::default() }
    }

    /// Observation encoding (actor, env, episode, step) for checks.
    pub fn obs_of(actor: u32, env: u32, episode: u64, step: u64) -> [f32; 3] {
        [actor as f32 * 100.0 + env as f32, episode as f32, step as f32]
    }

    pub fn insert_step(s: &mut SequenceStore, actor: u32, env: u32, episode: u64, step: u64, len: u64) {
        let h = header(actor, env, episode, step, len);
        s.insert(&h, &obs_of(actor, env, episode, step), &[step as f32 + 0.5]);
    }

    #[test]
    fn observation_statistics_are_per_dimension() {
        let mut s = SequenceStore::new(8, Dims { obs: 3, act: 1 });
        // obs_of: [actor * 100 + env, episode, step]; steps 0..=3 of actor 1.
        for step in 0..=3 {
            insert_step(&mut s, 1, 0, 0, step, 3);
        }
        let (mean, std) = s.obs_mean_std();
        assert_eq!(mean, [100.0, 0.0, 1.5]);
        assert_eq!(std[..2], [0.0, 0.0]);
        assert!((std[2] - 1.25f32.sqrt()).abs() < 1e-6, "{std:?}");
    }

    #[test]
    fn links_follow_streams_through_interleaving() {
        let mut s = SequenceStore::new(100, Dims { obs: 3, act: 1 });
        for step in 0..=4 {
            insert_step(&mut s, 0, 0, 0, step, 4);
            insert_step(&mut s, 1, 0, 0, step, 4);
        }
        assert_eq!(s.len(), 10);
        // Slot 0 (actor 0 step 0) -> 2 -> 4 -> 6 -> 8 (final obs).
        let mut cur = 0u32;
        let mut steps = vec![];
        while cur != NONE {
            steps.push(s.obs[cur as usize * 3 + 2]);
            assert_eq!(s.obs[cur as usize * 3], 0.0);
            cur = s.next[cur as usize];
        }
        assert_eq!(steps, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.breaks(), 0);
        assert_eq!(s.valid_starts(), 8);
    }

    #[test]
    fn eviction_is_fifo_and_unlinks() {
        let mut s = SequenceStore::new(4, Dims { obs: 3, act: 1 });
        for step in 0..6 {
            insert_step(&mut s, 0, 0, 0, step, 100);
        }
        assert_eq!(s.len(), 4);
        // Oldest stored is step 2, in slot 2; its back link is gone.
        let oldest = s.slot_of_age(0);
        assert_eq!(s.obs[oldest * 3 + 2], 2.0);
        assert_eq!(s.prev[oldest], NONE);
        assert_eq!(s.next[oldest] as usize, s.slot_of_age(1));
        assert_eq!(s.memory_bytes(), 4 * SequenceStore::bytes_per_transition(s.dims(), 0));
    }

    #[test]
    fn episode_returns_sum_complete_episodes_only() {
        let mut s = SequenceStore::new(100, Dims { obs: 3, act: 1 });
        for step in 0..=3 {
            insert_step(&mut s, 0, 0, 0, step, 3); // rewards 0, 1, 2 then final
        }
        insert_step(&mut s, 0, 0, 1, 0, 3); // unfinished episode
        assert_eq!(s.episode_returns(), vec![3.0]);
    }

    #[test]
    fn a_step_at_the_end_of_the_range_is_stored_without_overflow() {
        // From the wire or a file: no check bounds a step index.
        let mut s = SequenceStore::new(8, Dims { obs: 3, act: 1 });
        for step in [u64::MAX, u64::MAX, 0] {
            let h = TransitionHeader { step, sender: 1, ..Default::default() };
            s.insert(&h, &[0.0; 3], &[0.0]);
        }
        assert_eq!(s.len(), 3);
        assert_eq!(s.breaks(), 2);
    }

    #[test]
    fn a_gap_breaks_the_chain() {
        let mut s = SequenceStore::new(16, Dims { obs: 3, act: 1 });
        insert_step(&mut s, 0, 0, 0, 0, 10);
        insert_step(&mut s, 0, 0, 0, 1, 10);
        insert_step(&mut s, 0, 0, 0, 3, 10);
        assert_eq!(s.next[1], NONE);
        assert_eq!(s.breaks(), 1);
    }
}
