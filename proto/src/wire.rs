//! Wire types: the `#[repr(C)]` headers that travel in shared memory in front
//! of `[f32]` payloads, and the checks every received frame must pass.

use iceoryx2::prelude::ZeroCopySend;

/// Flag bits of [`TransitionHeader::flags`].
pub mod flags {
    /// First step of an episode: the learner starts h from a zero state.
    pub const FIRST: u32 = 1;
    /// The episode ended in a terminal state after this step (no bootstrap).
    pub const TERMINATED: u32 = 2;
    /// The episode was cut after this step (time limit, safety stop): bootstrap.
    pub const TRUNCATED: u32 = 4;
    /// This frame carries only the observation that follows the last step of
    /// an episode (its action is unused); it is never a training step itself.
    pub const FINAL_OBS: u32 = 8;
    /// All defined bits.
    pub const ALL: u32 = FIRST | TERMINATED | TRUNCATED | FINAL_OBS;
}

/// Header of one transition. The payload is `obs (obs_dim) ++ action (act_dim)`.
///
/// Step t carries o_t, the action a_t taken from it, and the reward r_{t+1}
/// that followed; o_{t+1} is the next frame of the same (actor, env) stream.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tcl::TransitionHeader.v1")]
pub struct TransitionHeader {
    /// Hash of the run id ([`run_hash`]), so a stray publisher is recognised.
    pub run: u64,
    /// Episode counter of this (actor, env) stream.
    pub episode: u64,
    /// Step index t within the episode.
    pub step: u64,
    /// Version of the parameter snapshot that chose the action (0 = random).
    pub policy_version: u64,
    /// CLOCK_MONOTONIC time of sending, in ns (latency metrics).
    pub stamp_ns: u64,
    /// Random id of the sending port instance (a restarted actor gets a new one).
    pub sender: u64,
    /// Frames this sender instance sent before this one (gap detection, acks).
    pub seq: u64,
    pub actor: u32,
    pub env: u32,
    /// Bits of [`flags`].
    pub flags: u32,
    pub obs_dim: u32,
    pub act_dim: u32,
    /// r_{t+1}.
    pub reward: f32,
}

impl TransitionHeader {
    /// Floats of the payload this header announces.
    pub fn payload_len(&self) -> usize {
        self.obs_dim as usize + self.act_dim as usize
    }
}

/// Header of a parameter snapshot; the payload is the flat `[f32]` of all
/// acting-network tensors in layout order.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tcl::ParamsHeader.v1")]
pub struct ParamsHeader {
    /// Monotonic snapshot version (starts at 1).
    pub version: u64,
    /// [`layout_hash`] of the network the floats belong to.
    pub layout_hash: u64,
    /// Number of floats.
    pub len: u64,
    /// Learner updates done when the snapshot was taken.
    pub updates: u64,
    /// CLOCK_MONOTONIC time of sending, in ns.
    pub stamp_ns: u64,
}

/// Header of a batch of windows (replay -> learner); the payload is one flat
/// `[f32]` laid out as [`BatchLayout`] says.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tcl::BatchHeader.v1")]
pub struct BatchHeader {
    /// Batches the replay has sent before this one.
    pub seq: u64,
    /// Transitions inserted into the replay when it was sampled.
    pub inserted: u64,
    pub n: u32,
    pub t: u32,
    pub obs_dim: u32,
    pub act_dim: u32,
    /// Leading steps of each window that are burn-in only.
    pub burn_in: u32,
    pub _pad: u32,
}

/// Where each array of a batch lies in its flat payload. All arrays are
/// `[n, t, dim]`, row-major; flags are 0.0 / 1.0.
///
/// - `obs`, `action`: o_t, a_t; `reward`: r_{t+1}.
/// - `prev_action`: a_{t-1} (zero at an episode's first step).
/// - `terminated`, `truncated`: the episode ended after this step.
/// - `mask`: 1 where the step is a real step (action and reward valid). The
///   step after an episode's last one carries its final observation with
///   mask 0; past it everything is 0. The next observation of step j is
///   `obs[j + 1]`.
/// - `first`: 1 where the step is its episode's first (zero LSTM state).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchLayout {
    pub n: usize,
    pub t: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
}

impl BatchLayout {
    /// Names of the arrays in payload order with their last dimension.
    pub fn arrays(&self) -> [(&'static str, usize); 8] {
        [
            ("obs", self.obs_dim),
            ("action", self.act_dim),
            ("prev_action", self.act_dim),
            ("reward", 1),
            ("terminated", 1),
            ("truncated", 1),
            ("mask", 1),
            ("first", 1),
        ]
    }

    /// Float range of array `name` in the payload.
    pub fn range(&self, name: &str) -> std::ops::Range<usize> {
        let mut start = 0;
        for (a, d) in self.arrays() {
            let len = self.n * self.t * d;
            if a == name {
                return start..start + len;
            }
            start += len;
        }
        panic!("no batch array named {name}")
    }

    /// Total floats of the payload.
    pub fn len(&self) -> usize {
        self.n * self.t * (2 * self.act_dim + self.obs_dim + 5)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn of_header(h: &BatchHeader) -> BatchLayout {
        BatchLayout { n: h.n as usize, t: h.t as usize, obs_dim: h.obs_dim as usize, act_dim: h.act_dim as usize }
    }
}

/// FNV-1a, 64 bit.
fn fnv1a(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// Hash of a run id, carried in every transition header.
pub fn run_hash(run_id: &str) -> u64 {
    fnv1a(FNV_OFFSET, run_id.as_bytes())
}

/// Hash of a network layout: the ordered (name, shape) of its tensors.
/// Two networks share a hash only if every name and shape agrees.
pub fn layout_hash<'a>(entries: impl IntoIterator<Item = (&'a str, &'a [i64])>) -> u64 {
    let mut h = FNV_OFFSET;
    for (name, shape) in entries {
        h = fnv1a(h, name.as_bytes());
        h = fnv1a(h, &[0xff]);
        h = fnv1a(h, &(shape.len() as u64).to_le_bytes());
        for d in shape {
            h = fnv1a(h, &d.to_le_bytes());
        }
    }
    h
}

/// Nanoseconds of CLOCK_MONOTONIC, comparable across processes of one host.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// What a receiver expects of every transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameShape {
    pub run: u64,
    pub obs_dim: u32,
    pub act_dim: u32,
}

/// Why a frame was rejected. Each names the sending actor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("actor {actor}: frame of another run (run hash {got:#x}, expected {want:#x})")]
    WrongRun { actor: u32, got: u64, want: u64 },
    #[error("actor {actor}: header {field} = {got}, expected {want}")]
    Dims { actor: u32, field: &'static str, got: u32, want: u32 },
    #[error("actor {actor}: payload has {got} floats, header announces {want}")]
    Length { actor: u32, got: usize, want: usize },
    #[error("actor {actor}: {field}[{index}] is not finite ({value})")]
    NonFinite { actor: u32, field: &'static str, index: usize, value: f32 },
    #[error("actor {actor}: unknown flag bits {bits:#x}")]
    Flags { actor: u32, bits: u32 },
}

impl FrameError {
    /// A short label for metrics.
    pub fn reason(&self) -> &'static str {
        match self {
            FrameError::WrongRun { .. } => "wrong_run",
            FrameError::Dims { .. } => "dims",
            FrameError::Length { .. } => "length",
            FrameError::NonFinite { .. } => "non_finite",
            FrameError::Flags { .. } => "flags",
        }
    }
}

/// Index and value of the first non-finite float.
pub fn first_non_finite(xs: &[f32]) -> Option<(usize, f32)> {
    xs.iter().position(|x| !x.is_finite()).map(|i| (i, xs[i]))
}

/// Checks a received transition against the expected shape.
pub fn check_transition(h: &TransitionHeader, payload: &[f32], want: &FrameShape) -> Result<(), FrameError> {
    let actor = h.actor;
    if h.run != want.run {
        return Err(FrameError::WrongRun { actor, got: h.run, want: want.run });
    }
    if h.obs_dim != want.obs_dim {
        return Err(FrameError::Dims { actor, field: "obs_dim", got: h.obs_dim, want: want.obs_dim });
    }
    if h.act_dim != want.act_dim {
        return Err(FrameError::Dims { actor, field: "act_dim", got: h.act_dim, want: want.act_dim });
    }
    if payload.len() != h.payload_len() {
        return Err(FrameError::Length { actor, got: payload.len(), want: h.payload_len() });
    }
    if h.flags & !flags::ALL != 0 {
        return Err(FrameError::Flags { actor, bits: h.flags & !flags::ALL });
    }
    if !h.reward.is_finite() {
        return Err(FrameError::NonFinite { actor, field: "reward", index: 0, value: h.reward });
    }
    let (obs, act) = payload.split_at(h.obs_dim as usize);
    if let Some((index, value)) = first_non_finite(obs) {
        return Err(FrameError::NonFinite { actor, field: "obs", index, value });
    }
    if h.flags & flags::FINAL_OBS == 0 {
        if let Some((index, value)) = first_non_finite(act) {
            return Err(FrameError::NonFinite { actor, field: "action", index, value });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> (TransitionHeader, Vec<f32>, FrameShape) {
        let shape = FrameShape { run: run_hash("r"), obs_dim: 3, act_dim: 2 };
        let h = TransitionHeader { run: shape.run, obs_dim: 3, act_dim: 2, reward: 1.0, ..Default::default() };
        (h, vec![0.0; 5], shape)
    }

    #[test]
    fn accepts_a_good_frame() {
        let (h, p, s) = good();
        check_transition(&h, &p, &s).unwrap();
    }

    #[test]
    fn rejects_each_kind_of_bad_frame() {
        let (h, p, s) = good();
        let e = check_transition(&h, &p[..4], &s).unwrap_err();
        assert_eq!(e, FrameError::Length { actor: 0, got: 4, want: 5 });
        let mut bad = h;
        bad.obs_dim = 4;
        assert_eq!(check_transition(&bad, &p, &s).unwrap_err().reason(), "dims");
        let mut p2 = p.clone();
        p2[4] = f32::NAN;
        let e = check_transition(&h, &p2, &s).unwrap_err();
        assert!(matches!(e, FrameError::NonFinite { field: "action", index: 1, .. }), "{e}");
        p2[4] = 0.0;
        p2[1] = f32::INFINITY;
        let e = check_transition(&h, &p2, &s).unwrap_err();
        assert!(matches!(e, FrameError::NonFinite { field: "obs", index: 1, .. }), "{e}");
        let mut bad = h;
        bad.reward = f32::NEG_INFINITY;
        assert!(matches!(check_transition(&bad, &p, &s), Err(FrameError::NonFinite { field: "reward", .. })));
        let mut bad = h;
        bad.flags = 64;
        assert_eq!(check_transition(&bad, &p, &s).unwrap_err().reason(), "flags");
        let mut bad = h;
        bad.run = 7;
        assert_eq!(check_transition(&bad, &p, &s).unwrap_err().reason(), "wrong_run");
    }

    #[test]
    fn batch_layout_tiles_the_payload() {
        let l = BatchLayout { n: 3, t: 4, obs_dim: 5, act_dim: 2 };
        let mut end = 0;
        for (name, d) in l.arrays() {
            let r = l.range(name);
            assert_eq!(r.start, end);
            assert_eq!(r.len(), 3 * 4 * d);
            end = r.end;
        }
        assert_eq!(end, l.len());
    }

    #[test]
    fn layout_hash_separates_names_and_shapes() {
        let a = layout_hash([("w", &[2i64, 3][..]), ("b", &[3][..])]);
        assert_eq!(a, layout_hash([("w", &[2i64, 3][..]), ("b", &[3][..])]));
        assert_ne!(a, layout_hash([("w", &[3i64, 2][..]), ("b", &[3][..])]));
        assert_ne!(a, layout_hash([("v", &[2i64, 3][..]), ("b", &[3][..])]));
        assert_ne!(a, layout_hash([("w", &[2i64, 3, 1][..]), ("b", &[3][..])]));
    }
}
