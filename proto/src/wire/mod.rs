//! Wire types: the `#[repr(C)]` headers that travel in shared memory in front
//! of `[f32]` payloads, and the checks every received frame must pass. The
//! batch payload's arrays and their views are in [`batch`] (re-exported
//! here: [`BatchLayout`], [`BatchView`]).

use iceoryx2::prelude::ZeroCopySend;

pub mod batch;
pub use batch::{BatchArray, BatchArrays, BatchLayout, BatchView, BatchViewMut, LayoutMismatch};

/// Flag bits of [`TransitionHeader::flags`].
pub mod flags {
    /// First step of an episode: the learner starts h from a zero state.
    pub const FIRST: u32 = 1;
    /// The episode ended in a terminal state after this step (no bootstrap).
    pub const TERMINATED: u32 = 2;
    /// The episode was cut after this step (time limit, safety stop): bootstrap.
    pub const TRUNCATED: u32 = 4;
    /// This record carries only the observation that follows the last step of
    /// an episode (its action is unused); it is never a training step itself.
    pub const FINAL_OBS: u32 = 8;
    /// All defined bits.
    pub const ALL: u32 = FIRST | TERMINATED | TRUNCATED | FINAL_OBS;
}

/// One transition as senders and receivers see it: its obs (obs_dim),
/// action (act_dim) and acting state (state_dim: the recurrent state the
/// policy had before this step, with `learner.initial_state = "stored"`)
/// travel beside it. On the wire it is a record of a
/// frame ([`FrameHeader`], [`encode_record`]); run, sender, seq, stamp,
/// actor and dims are the frame's.
///
/// Step t carries o_t, the action a_t taken from it, and the reward r_{t+1}
/// that followed; o_{t+1} is the next transition of the same (actor, env) stream.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq)]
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
    /// Frames this sender instance sent before the one carrying this
    /// transition (gap detection, acks).
    pub seq: u64,
    pub actor: u32,
    pub env: u32,
    /// Bits of [`flags`].
    pub flags: u32,
    pub obs_dim: u32,
    pub act_dim: u32,
    pub state_dim: u32,
    /// r_{t+1}.
    pub reward: f32,
    /// log pi(a_t|o_t) of the behaviour policy, where the action was
    /// sampled from it (SAC, PPO: the tanh-Gaussian density in the unit
    /// box); 0 where it was not (TD3's noise, the random phase).
    pub log_prob: f32,
}

impl TransitionHeader {
    /// Floats of the payload this header announces.
    pub fn payload_len(&self) -> usize {
        self.obs_dim as usize + self.act_dim as usize + self.state_dim as usize
    }
}

/// Header of one `transitions` frame: `count` records of one sender, each
/// [`RECORD_META`] words of per-transition fields then obs ++ action ++
/// state ([`record_len`] floats). An actor with E envs sends one frame per
/// step.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tcl::FrameHeader.v6")]
pub struct FrameHeader {
    /// Hash of the run id ([`run_hash`]), so a stray publisher is recognised.
    pub run: u64,
    /// Random id of the sending port instance (a restarted actor gets a new one).
    pub sender: u64,
    /// Frames this sender instance sent before this one (gap detection, acks).
    pub seq: u64,
    /// CLOCK_MONOTONIC time of sending, in ns (latency metrics).
    pub stamp_ns: u64,
    /// The oldest frame this sender still keeps to send again: frames of it
    /// below this one that a replay lacks are lost for good (a replay that
    /// lost what it had acknowledged), so the replay takes this frame
    /// without waiting for them.
    pub kept_from: u64,
    pub actor: u32,
    /// Records in the payload.
    pub count: u32,
    pub obs_dim: u32,
    pub act_dim: u32,
    pub state_dim: u32,
    /// The replay instance this frame is addressed to (from the acks
    /// board's header): a frame sent to a replay that has since restarted is
    /// dropped there and resent by its sender.
    pub replay: u32,
}

/// Words in front of each record's obs and action: episode, step and
/// policy version (u64 each, low word first), env, flags (u32), the
/// reward and the behaviour log-probability (f32), all as f32 bit patterns.
pub const RECORD_META: usize = 10;

/// Floats of one record.
pub fn record_len(obs_dim: usize, act_dim: usize, state_dim: usize) -> usize {
    RECORD_META + obs_dim + act_dim + state_dim
}

fn word(x: u32) -> f32 {
    f32::from_bits(x)
}

/// The [`RECORD_META`] words of `h`.
pub fn record_meta(h: &TransitionHeader) -> [f32; RECORD_META] {
    [
        word(h.episode as u32),
        word((h.episode >> 32) as u32),
        word(h.step as u32),
        word((h.step >> 32) as u32),
        word(h.policy_version as u32),
        word((h.policy_version >> 32) as u32),
        word(h.env),
        word(h.flags),
        h.reward,
        h.log_prob,
    ]
}

/// Writes the per-transition fields of `h` and `obs ++ action ++ state`
/// into `out` ([`record_len`] floats).
pub fn encode_record(h: &TransitionHeader, obs: &[f32], action: &[f32], state: &[f32], out: &mut [f32]) {
    out[..RECORD_META].copy_from_slice(&record_meta(h));
    let (o, rest) = out[RECORD_META..].split_at_mut(obs.len());
    o.copy_from_slice(obs);
    let (a, st) = rest.split_at_mut(action.len());
    a.copy_from_slice(action);
    st.copy_from_slice(state);
}

/// The transition of record `rec` (from [`encode_record`]) of frame `f`.
pub fn decode_record(f: &FrameHeader, rec: &[f32]) -> TransitionHeader {
    let w = |i: usize| rec[i].to_bits();
    let wide = |i: usize| w(i) as u64 | (w(i + 1) as u64) << 32;
    TransitionHeader {
        run: f.run,
        episode: wide(0),
        step: wide(2),
        policy_version: wide(4),
        stamp_ns: f.stamp_ns,
        sender: f.sender,
        seq: f.seq,
        actor: f.actor,
        env: w(6),
        flags: w(7),
        obs_dim: f.obs_dim,
        act_dim: f.act_dim,
        state_dim: f.state_dim,
        reward: rec[8],
        log_prob: rec[9],
    }
}

/// One record of a frame that passed [`check_frame`]: its header, obs,
/// action and state.
pub fn split_record<'a>(f: &FrameHeader, rec: &'a [f32]) -> (TransitionHeader, &'a [f32], &'a [f32], &'a [f32]) {
    let h = decode_record(f, rec);
    let (obs, rest) = rec[RECORD_META..].split_at(f.obs_dim as usize);
    let (action, state) = rest.split_at(f.act_dim as usize);
    (h, obs, action, state)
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
#[type_name("tcl::BatchHeader.v3")]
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
    /// Floats of each window's initial acting state (0 = none).
    pub state_dim: u32,
}

/// FNV-1a, 64 bit.
fn fnv1a(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// Hash of a run id, carried in every transition header.
pub fn run_hash(run_id: &str) -> u64 {
    text_hash(run_id)
}

/// FNV-1a of a text (stable across builds and hosts).
pub fn text_hash(text: &str) -> u64 {
    fnv1a(FNV_OFFSET, text.as_bytes())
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
    pub state_dim: u32,
    /// Actor ids are `0..max_actors` (the run's publishers).
    pub max_actors: u32,
}

/// Which transition of a frame: env, episode, step and the frame's seq.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Where {
    pub env: u32,
    pub episode: u64,
    pub step: u64,
    pub frame: u64,
}

impl std::fmt::Display for Where {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "env {} episode {} step {} (frame {})", self.env, self.episode, self.step, self.frame)
    }
}

/// Why a frame or one of its transitions was rejected. Each names the
/// sending actor; a transition's error also says which one it is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("actor {actor}: frame of another run (run hash {got:#x}, expected {want:#x})")]
    WrongRun { actor: u32, got: u64, want: u64 },
    #[error("actor {actor}: header {field} = {got}, expected {want}")]
    Dims { actor: u32, field: &'static str, got: u32, want: u32 },
    #[error("actor {actor}: payload has {got} floats, header announces {want}")]
    Length { actor: u32, got: usize, want: usize },
    #[error("actor id {actor} out of range: this run has actor ids 0..{limit}")]
    Actor { actor: u32, limit: u32 },
    #[error("actor {actor} {at}: {field}[{index}] is not finite ({value})")]
    NonFinite { actor: u32, at: Where, field: &'static str, index: usize, value: f32 },
    #[error("actor {actor} {at}: unknown flag bits {bits:#x}")]
    Flags { actor: u32, at: Where, bits: u32 },
}

impl FrameError {
    /// A short label for metrics.
    pub fn reason(&self) -> &'static str {
        match self {
            FrameError::WrongRun { .. } => "wrong_run",
            FrameError::Dims { .. } => "dims",
            FrameError::Length { .. } => "length",
            FrameError::Actor { .. } => "actor",
            FrameError::NonFinite { .. } => "non_finite",
            FrameError::Flags { .. } => "flags",
        }
    }
}

/// Index and value of the first non-finite float.
pub fn first_non_finite(xs: &[f32]) -> Option<(usize, f32)> {
    // Branch-free scan first (vectorises): a float is NaN or infinite
    // exactly when its exponent bits are all ones.
    const EXP: u32 = 0x7f80_0000;
    if xs.iter().fold(false, |bad, x| bad | (x.to_bits() & EXP == EXP)) {
        xs.iter().position(|x| !x.is_finite()).map(|i| (i, xs[i]))
    } else {
        None
    }
}

/// Checks a received frame against the expected shape: run, dims and that
/// the payload holds exactly `count` records. A frame that fails carries
/// nothing usable.
pub fn check_frame(h: &FrameHeader, payload: &[f32], want: &FrameShape) -> Result<(), FrameError> {
    let actor = h.actor;
    if h.run != want.run {
        return Err(FrameError::WrongRun { actor, got: h.run, want: want.run });
    }
    // Per-actor tables (receipts, staging) are indexed by it.
    if actor >= want.max_actors {
        return Err(FrameError::Actor { actor, limit: want.max_actors });
    }
    if h.obs_dim != want.obs_dim {
        return Err(FrameError::Dims { actor, field: "obs_dim", got: h.obs_dim, want: want.obs_dim });
    }
    if h.act_dim != want.act_dim {
        return Err(FrameError::Dims { actor, field: "act_dim", got: h.act_dim, want: want.act_dim });
    }
    if h.state_dim != want.state_dim {
        return Err(FrameError::Dims { actor, field: "state_dim", got: h.state_dim, want: want.state_dim });
    }
    let one = record_len(h.obs_dim as usize, h.act_dim as usize, h.state_dim as usize);
    // Checked: count comes off the wire.
    let want_len = (h.count as usize).saturating_mul(one);
    if payload.len() != want_len || h.count == 0 {
        return Err(FrameError::Length { actor, got: payload.len(), want: want_len.max(one) });
    }
    Ok(())
}

/// Checks one decoded transition: known flags and finite values (a final
/// observation's action is unused and not checked).
pub fn check_record(h: &TransitionHeader, obs: &[f32], act: &[f32], state: &[f32]) -> Result<(), FrameError> {
    let actor = h.actor;
    let at = Where { env: h.env, episode: h.episode, step: h.step, frame: h.seq };
    if h.flags & !flags::ALL != 0 {
        return Err(FrameError::Flags { actor, at, bits: h.flags & !flags::ALL });
    }
    if !h.reward.is_finite() {
        return Err(FrameError::NonFinite { actor, at, field: "reward", index: 0, value: h.reward });
    }
    if !h.log_prob.is_finite() {
        return Err(FrameError::NonFinite { actor, at, field: "log_prob", index: 0, value: h.log_prob });
    }
    if let Some((index, value)) = first_non_finite(obs) {
        return Err(FrameError::NonFinite { actor, at, field: "obs", index, value });
    }
    if h.flags & flags::FINAL_OBS == 0 {
        if let Some((index, value)) = first_non_finite(act) {
            return Err(FrameError::NonFinite { actor, at, field: "action", index, value });
        }
    }
    if let Some((index, value)) = first_non_finite(state) {
        return Err(FrameError::NonFinite { actor, at, field: "state", index, value });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> (FrameHeader, TransitionHeader, Vec<f32>, FrameShape) {
        let shape = FrameShape { run: run_hash("r"), obs_dim: 3, act_dim: 2, state_dim: 0, max_actors: 8 };
        let f = FrameHeader { run: shape.run, obs_dim: 3, act_dim: 2, count: 1, actor: 4, ..Default::default() };
        let h = TransitionHeader { reward: 1.0, ..decode_record(&f, &[0.0; RECORD_META]) };
        (f, h, vec![0.0; 5], shape)
    }

    #[test]
    fn records_round_trip_every_field() {
        let f = FrameHeader { run: 1, sender: 2, seq: 3, stamp_ns: 4, kept_from: 3, actor: 5, count: 1, obs_dim: 2, act_dim: 1, state_dim: 2, replay: 0 };
        let h = TransitionHeader {
            episode: u64::MAX - 7,
            step: 1 << 40 | 3,
            policy_version: 0xdead_beef_0000_0001,
            env: u32::MAX,
            flags: flags::FIRST | flags::TRUNCATED,
            reward: -0.25,
            log_prob: -3.5,
            ..Default::default()
        };
        let mut rec = vec![0.0; record_len(2, 1, 2)];
        encode_record(&h, &[1.5, f32::MIN_POSITIVE], &[-3.0], &[0.25, -7.0], &mut rec);
        let back = decode_record(&f, &rec);
        assert_eq!((back.episode, back.step, back.policy_version, back.env, back.flags, back.reward, back.log_prob), (h.episode, h.step, h.policy_version, h.env, h.flags, h.reward, h.log_prob));
        assert_eq!((back.run, back.sender, back.seq, back.stamp_ns, back.actor, back.obs_dim, back.act_dim, back.state_dim), (1, 2, 3, 4, 5, 2, 1, 2));
        assert_eq!(&rec[RECORD_META..], &[1.5, f32::MIN_POSITIVE, -3.0, 0.25, -7.0]);
        assert_eq!(back.payload_len(), 5);
    }

    #[test]
    fn accepts_a_good_frame() {
        let (f, h, p, s) = good();
        check_frame(&f, &vec![0.0; record_len(3, 2, 0)], &s).unwrap();
        check_record(&h, &p[..3], &p[3..], &[]).unwrap();
        let two = FrameHeader { count: 2, ..f };
        check_frame(&two, &vec![0.0; 2 * record_len(3, 2, 0)], &s).unwrap();
    }

    #[test]
    fn rejects_each_kind_of_bad_frame() {
        let (f, h, p, s) = good();
        let e = check_frame(&f, &vec![0.0; record_len(3, 2, 0) - 1], &s).unwrap_err();
        assert_eq!(e, FrameError::Length { actor: 4, got: 14, want: 15 });
        let e = check_frame(&FrameHeader { count: 0, ..f }, &[], &s).unwrap_err();
        assert_eq!(e.reason(), "length");
        assert_eq!(check_frame(&FrameHeader { obs_dim: 4, ..f }, &[0.0; 16], &s).unwrap_err().reason(), "dims");
        assert_eq!(check_frame(&FrameHeader { run: 7, ..f }, &[0.0; 15], &s).unwrap_err().reason(), "wrong_run");
        // An actor id beyond the run's publishers (per-actor tables are
        // indexed by it: u32::MAX once asked staging for ~275 GB).
        for actor in [8, u32::MAX] {
            let e = check_frame(&FrameHeader { actor, ..f }, &[0.0; 15], &s).unwrap_err();
            assert_eq!(e, FrameError::Actor { actor, limit: 8 });
            assert!(e.to_string().contains("0..8"), "{e}");
        }
        check_frame(&FrameHeader { actor: 7, ..f }, &[0.0; 15], &s).unwrap();
        let mut p2 = p.clone();
        p2[4] = f32::NAN;
        let e = check_record(&TransitionHeader { env: 2, episode: 5, step: 9, ..h }, &p2[..3], &p2[3..], &[]).unwrap_err();
        assert!(matches!(e, FrameError::NonFinite { field: "action", index: 1, .. }), "{e}");
        assert!(e.to_string().starts_with("actor 4 env 2 episode 5 step 9 (frame 0): action[1]"), "{e}");
        // A final observation's action is unused: not checked.
        check_record(&TransitionHeader { flags: flags::FINAL_OBS, ..h }, &p2[..3], &p2[3..], &[]).unwrap();
        p2[4] = 0.0;
        p2[1] = f32::INFINITY;
        let e = check_record(&h, &p2[..3], &p2[3..], &[]).unwrap_err();
        assert!(matches!(e, FrameError::NonFinite { field: "obs", index: 1, .. }), "{e}");
        let bad = TransitionHeader { reward: f32::NEG_INFINITY, ..h };
        assert!(matches!(check_record(&bad, &p[..3], &p[3..], &[]), Err(FrameError::NonFinite { field: "reward", .. })));
        let bad = TransitionHeader { log_prob: f32::NAN, ..h };
        assert!(matches!(check_record(&bad, &p[..3], &p[3..], &[]), Err(FrameError::NonFinite { field: "log_prob", .. })));
        // The acting state: its width must be the run's, its values finite.
        assert_eq!(check_frame(&FrameHeader { state_dim: 2, ..f }, &[0.0; 17], &s).unwrap_err().reason(), "dims");
        let e = check_record(&h, &p[..3], &p[3..], &[0.0, f32::NAN]).unwrap_err();
        assert!(matches!(e, FrameError::NonFinite { field: "state", index: 1, .. }), "{e}");
        // A count that overflows the length is a length error, not a panic.
        let huge = FrameHeader { count: u32::MAX, ..f };
        assert_eq!(check_frame(&huge, &[0.0; 15], &s).unwrap_err().reason(), "length");
        let bad = TransitionHeader { flags: 64, ..h };
        assert_eq!(check_record(&bad, &p[..3], &p[3..], &[]).unwrap_err().reason(), "flags");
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
