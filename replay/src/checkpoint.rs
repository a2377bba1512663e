//! Checkpoints of the store, the limiter and the sampler RNG.
//!
//! File format (little endian), also used for offline datasets:
//!
//! ```text
//! magic    8 bytes  "TCLRPLY1"
//! meta_len u64      length of meta
//! meta     `Meta`, field by field (`meta_codec`)
//! state_dim u32     floats of acting state per slot (format 3 on; older
//!          files have none)
//! arrays   for each stored slot, oldest first: obs f32 x obs_dim, then
//!          action f32 x act_dim, reward f32, log_prob f32 (format 2 on;
//!          format 1 files load with 0), flags u32, policy_version u64,
//!          next u32 (age of the stream's next step, u32::MAX = none),
//!          state f32 x state_dim
//! crc32    u32      CRC-32 of every byte before it
//! ```
//!
//! Writes are atomic: a temp file in the same directory, fsync, rename,
//! fsync of the directory. A file that fails any check is reported and never
//! loaded.

use crate::limiter::LimiterState;
use crate::store::{Dims, SequenceStore, StreamTail};
use serde::{Deserialize, Serialize};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"TCLRPLY1";
/// The format this build writes; it reads this, format 2 (no acting
/// state) and format 1 (no log_prob either).
const FORMAT: u32 = 3;

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {path}: {err}")]
    Io { path: PathBuf, err: std::io::Error },
    #[error("checkpoint {path} is not a replay checkpoint (bad magic)")]
    Magic { path: PathBuf },
    #[error("checkpoint {path} is truncated: {what}")]
    Truncated { path: PathBuf, what: String },
    #[error("checkpoint {path} is corrupt: CRC-32 {got:#010x}, expected {want:#010x}")]
    Checksum { path: PathBuf, got: u32, want: u32 },
    #[error("checkpoint {path}: metadata unreadable: {msg}")]
    Meta { path: PathBuf, msg: String },
    #[error("checkpoint {path} holds obs {got_obs} / action {got_act}, this replay stores {want_obs} / {want_act}")]
    Dims { path: PathBuf, got_obs: usize, got_act: usize, want_obs: usize, want_act: usize },
}

/// Everything but the arrays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    pub format: u32,
    pub dims: Dims,
    pub capacity: usize,
    pub written: u64,
    pub stored: usize,
    pub breaks: u64,
    pub limiter: LimiterState,
    pub rng: [u64; 4],
    /// Stream tails, `slot` as an age.
    pub tails: Vec<StreamTail>,
    /// Free text: task name, run id, what produced the file.
    pub note: String,
}

/// A restored replay state.
pub struct Restored {
    pub store: SequenceStore,
    pub limiter: LimiterState,
    pub rng: [u64; 4],
    pub note: String,
    /// The capacity the file was written with (the store's may be smaller).
    pub capacity: usize,
    /// The oldest stored transitions left out because the capacity asked
    /// for was smaller than what the file holds.
    pub dropped: usize,
}

struct CrcWriter<W: Write> {
    inner: W,
    crc: crc32fast::Hasher,
}

impl<W: Write> Write for CrcWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.crc.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Writes `store` (+ limiter, rng) to `path` atomically.
pub fn save(path: &Path, store: &SequenceStore, limiter: LimiterState, rng: [u64; 4], note: &str) -> Result<(), CheckpointError> {
    let io = |err| CheckpointError::Io { path: path.to_owned(), err };
    // Unique to this call: an export and a checkpoint of one path never
    // share a temporary.
    let tmp = proto::durable::temp_path(path);
    let meta = Meta {
        format: FORMAT,
        dims: store.dims(),
        capacity: store.capacity(),
        written: store.inserted(),
        stored: store.len(),
        breaks: store.breaks(),
        limiter,
        rng,
        tails: store.tails_by_age(),
        note: note.to_owned(),
    };
    let meta_bytes = crate::meta_codec::encode(&meta);
    // On any I/O error the temporary goes and `path` stays as it was.
    if let Err(e) = write_body(&tmp, &meta_bytes, store) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    proto::durable::commit(&tmp, path).map_err(io)
}

/// Magic, metadata and every stored transition oldest first, then the CRC.
fn write_body(tmp: &Path, meta_bytes: &[u8], store: &SequenceStore) -> std::io::Result<()> {
    let file = std::fs::File::create(tmp)?;
    let mut w = CrcWriter { inner: BufWriter::with_capacity(1 << 20, file), crc: crc32fast::Hasher::new() };
    w.write_all(MAGIC)?;
    w.write_all(&(meta_bytes.len() as u64).to_le_bytes())?;
    w.write_all(meta_bytes)?;
    let d = store.dims();
    let sd = store.state_dim();
    w.write_all(&(sd as u32).to_le_bytes())?;
    for i in 0..store.len() {
        let s = store.slot_of_age(i);
        write_f32s(&mut w, &store.obs[s * d.obs..(s + 1) * d.obs])?;
        write_f32s(&mut w, &store.action[s * d.act..(s + 1) * d.act])?;
        w.write_all(&store.reward[s].to_le_bytes())?;
        w.write_all(&store.log_prob[s].to_le_bytes())?;
        w.write_all(&store.flags[s].to_le_bytes())?;
        w.write_all(&store.policy_version[s].to_le_bytes())?;
        let next = store.next_age(s).map(|a| a as u32).unwrap_or(u32::MAX);
        w.write_all(&next.to_le_bytes())?;
        write_f32s(&mut w, store.state_at(s))?;
    }
    let crc = w.crc.clone().finalize();
    let mut inner = w.inner;
    inner.write_all(&crc.to_le_bytes())?;
    inner.into_inner().map_err(|e| e.into_error())?;
    Ok(())
}

fn write_f32s(w: &mut impl Write, xs: &[f32]) -> std::io::Result<()> {
    for x in xs {
        w.write_all(&x.to_le_bytes())?;
    }
    Ok(())
}

/// The previous checkpoint kept beside `path`: `<name>.prev`.
pub fn previous_of(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!("{name}.prev"))
}

/// [`save`], keeping the file it replaces as [`previous_of`] `path` (a hard
/// link made before the replacement: `path` itself never goes missing, and
/// the previous generation costs no copy).
pub fn save_keeping_previous(path: &Path, store: &SequenceStore, limiter: LimiterState, rng: [u64; 4], note: &str) -> Result<(), CheckpointError> {
    if path.exists() {
        let io = |err| CheckpointError::Io { path: path.to_owned(), err };
        let prev = previous_of(path);
        let tmp = proto::durable::temp_path(&prev);
        std::fs::hard_link(path, &tmp).map_err(io)?;
        if let Err(e) = std::fs::rename(&tmp, &prev) {
            let _ = std::fs::remove_file(&tmp);
            return Err(io(e));
        }
    }
    save(path, store, limiter, rng, note)
}

/// [`load`] of `path`, or of [`previous_of`] it when `path` is missing or
/// damaged (the reason is returned beside the state); a checkpoint of
/// other dims is refused, never skipped.
pub fn load_with_fallback(path: &Path, dims: Option<Dims>, capacity: Option<usize>) -> Result<(Restored, Option<String>), CheckpointError> {
    let why = match load(path, dims, capacity) {
        Ok(r) => return Ok((r, None)),
        Err(e @ CheckpointError::Dims { .. }) => return Err(e),
        Err(e) => e,
    };
    let prev = previous_of(path);
    if !prev.exists() {
        return Err(why);
    }
    let r = load(&prev, dims, capacity)?;
    Ok((r, Some(why.to_string())))
}

/// Widest acting state a file may claim beside an observation's change:
/// (h, c) of the widest LSTM a config allows.
const MAX_STATE_DIM: usize = 2 * 65536;

/// Reads and verifies a checkpoint; `dims` must match the running replay
/// (`None` accepts any). The store holds the newest transitions that fit
/// `capacity`; without one, exactly those stored (a file's claimed capacity
/// is not allocated on its word; it is in [`Restored::capacity`]).
pub fn load(path: &Path, dims: Option<Dims>, capacity: Option<usize>) -> Result<Restored, CheckpointError> {
    let io = |err| CheckpointError::Io { path: path.to_owned(), err };
    let bytes = {
        let mut f = BufReader::new(std::fs::File::open(path).map_err(io)?);
        let mut v = Vec::new();
        f.read_to_end(&mut v).map_err(io)?;
        v
    };
    decode(&bytes, path, dims, capacity)
}

/// [`load`] of a file's bytes (`path` names it in errors).
pub fn decode(bytes: &[u8], path: &Path, dims: Option<Dims>, capacity: Option<usize>) -> Result<Restored, CheckpointError> {
    let truncated = |what: &str| CheckpointError::Truncated { path: path.to_owned(), what: what.to_owned() };
    if bytes.len() < 8 + 8 + 4 {
        return Err(truncated("shorter than the fixed header"));
    }
    if &bytes[..8] != MAGIC {
        return Err(CheckpointError::Magic { path: path.to_owned() });
    }
    let meta_len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    if meta_len > bytes.len() - 20 {
        return Err(truncated("metadata runs past the end"));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 4);
    let want = u32::from_le_bytes(tail.try_into().unwrap());
    let got = crc32fast::hash(body);
    // The checksum before anything is decoded: a corrupt length never
    // reaches an allocation.
    if got != want {
        return Err(CheckpointError::Checksum { path: path.to_owned(), got, want });
    }
    // A file with a valid CRC may still be hostile: the metadata decoder
    // bounds every length by the bytes it has, and every size below is
    // checked.
    let meta = crate::meta_codec::decode(&body[16..16 + meta_len]).map_err(|msg| CheckpointError::Meta { path: path.to_owned(), msg })?;
    if meta.format == 0 || meta.format > FORMAT {
        return Err(CheckpointError::Meta { path: path.to_owned(), msg: format!("format {} (this build reads 1 to {FORMAT})", meta.format) });
    }
    let has_log_prob = meta.format >= 2;
    // Format 3 on: the acting-state width, right after the metadata.
    let mut arrays = 16 + meta_len;
    let sd = if meta.format >= 3 {
        let Some(b) = body.get(arrays..arrays + 4) else {
            return Err(truncated("no acting-state width after the metadata"));
        };
        arrays += 4;
        u32::from_le_bytes(b.try_into().unwrap()) as usize
    } else {
        0
    };
    let d = meta.dims;
    // (h, c) of an LSTM the config allows (lstm_hidden <= 65536) and an
    // observation's change; a wider claim is a damaged or hostile file,
    // refused before any allocation.
    let most = MAX_STATE_DIM.saturating_add(d.obs);
    if sd > most {
        return Err(CheckpointError::Meta { path: path.to_owned(), msg: format!("{sd} floats of acting state per transition (at most {most})") });
    }
    let per = d
        .obs
        .checked_add(d.act)
        .and_then(|x| x.checked_add(sd))
        .and_then(|x| x.checked_mul(4))
        .map(|x| x + 4 + if has_log_prob { 4 } else { 0 } + 4 + 8 + 4);
    let need = per.and_then(|per| meta.stored.checked_mul(per)).and_then(|x| x.checked_add(arrays));
    let (Some(per), Some(need)) = (per, need) else {
        return Err(CheckpointError::Meta { path: path.to_owned(), msg: format!("dims {:?} and {} transitions overflow", (d.obs, d.act, sd), meta.stored) });
    };
    if body.len() != need {
        return Err(truncated(&format!("{} bytes of arrays, {} expected for {} transitions", body.len() as i64 - arrays as i64, need - arrays, meta.stored)));
    }
    if let Some(w) = dims {
        if w != d {
            return Err(CheckpointError::Dims { path: path.to_owned(), got_obs: d.obs, got_act: d.act, want_obs: w.obs, want_act: w.act });
        }
    }
    let cap = capacity.unwrap_or(meta.capacity.min(meta.stored)).max(1);
    // Dims come from the file: the store they ask for must fit in memory.
    let want = SequenceStore::bytes_per_transition(d, sd).checked_mul(cap);
    let avail = crate::store::available_memory().unwrap_or(u64::MAX);
    if want.is_none_or(|b| b as u64 > avail) {
        return Err(CheckpointError::Meta { path: path.to_owned(), msg: format!("a store of {cap} transitions of obs {} + action {} + state {sd} floats needs more than the {avail} bytes of memory available", d.obs, d.act) });
    }
    let mut store = SequenceStore::with_state(cap, d, sd);
    let skip = meta.stored.saturating_sub(cap);
    let mut at = arrays + skip * per;
    let f32s = |b: &[u8]| b.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect::<Vec<f32>>();
    let mut next_ages = Vec::with_capacity(meta.stored - skip);
    for _ in skip..meta.stored {
        let obs = f32s(&body[at..at + 4 * d.obs]);
        at += 4 * d.obs;
        let action = f32s(&body[at..at + 4 * d.act]);
        at += 4 * d.act;
        let word = |o: usize| u32::from_le_bytes(body[at + o..at + o + 4].try_into().unwrap());
        let reward = f32::from_bits(word(0));
        at += 4;
        let log_prob = if has_log_prob {
            at += 4;
            f32::from_bits(u32::from_le_bytes(body[at - 4..at].try_into().unwrap()))
        } else {
            0.0
        };
        let word = |o: usize| u32::from_le_bytes(body[at + o..at + o + 4].try_into().unwrap());
        let flags = word(0);
        let policy_version = u64::from_le_bytes(body[at + 4..at + 12].try_into().unwrap());
        let next = word(12);
        at += 16;
        let state = f32s(&body[at..at + 4 * sd]);
        at += 4 * sd;
        store.push_restored(&obs, &action, &state, reward, log_prob, flags, policy_version);
        next_ages.push(if next == u32::MAX { None } else { Some(next as usize) });
    }
    store.finish_restore(&next_ages, skip, &meta.tails, meta.written, meta.breaks);
    Ok(Restored { store, limiter: meta.limiter, rng: meta.rng, note: meta.note, capacity: meta.capacity, dropped: skip })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::insert_step;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tcl-replay-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    fn filled() -> SequenceStore {
        let mut s = SequenceStore::new(50, Dims { obs: 3, act: 1 });
        for k in 0..80u64 {
            let (a, ep, step) = ((k % 2) as u32, k / 20, (k / 2) % 10);
            insert_step(&mut s, a, 0, ep, step, 9);
        }
        s
    }

    #[test]
    fn round_trip_restores_windows_and_counters() {
        let s = filled();
        let p = temp("rt.ckpt");
        save(&p, &s, LimiterState { inserts: 80, samples: 7 }, [1, 2, 3, 4], "note").unwrap();
        let r = load(&p, Some(s.dims()), None).unwrap();
        assert_eq!(r.limiter, LimiterState { inserts: 80, samples: 7 });
        assert_eq!(r.rng, [1, 2, 3, 4]);
        assert_eq!(r.store.len(), 50);
        assert_eq!(r.store.inserted(), 80);
        // Same windows: same obs along every chain, oldest first.
        let l = proto::wire::BatchLayout { n: 1, t: 6, obs_dim: 3, act_dim: 1, state_dim: 0 };
        for i in 0..50 {
            let (a, b) = (s.slot_of_age(i), r.store.slot_of_age(i));
            let mut x = vec![0.0; l.len()];
            let mut y = vec![0.0; l.len()];
            crate::sample::write_window(&s, a, 0, &l, &mut x);
            crate::sample::write_window(&r.store, b, 0, &l, &mut y);
            // The first stored step of a stream lost its predecessor in both.
            assert_eq!(x, y, "window at age {i} differs after restore");
        }
        // Inserting after the restore continues the streams.
        let mut a = s.clone();
        let mut b = r.store;
        insert_step(&mut a, 0, 0, 3, 9, 9);
        insert_step(&mut b, 0, 0, 3, 9, 9);
        assert_eq!(a.breaks(), b.breaks());
        assert_eq!(b.inserted(), 81);
        // A smaller capacity keeps the newest.
        let r = load(&p, None, Some(20)).unwrap();
        assert_eq!(r.store.len(), 20);
        for i in 0..20 {
            let (x0, y0) = (s.slot_of_age(30 + i), r.store.slot_of_age(i));
            let mut x = vec![0.0; l.len()];
            let mut y = vec![0.0; l.len()];
            crate::sample::write_window(&s, x0, 0, &l, &mut x);
            crate::sample::write_window(&r.store, y0, 0, &l, &mut y);
            // prev_action of the first kept step may be lost; compare the rest.
            let obs = l.range(proto::wire::BatchArray::Obs);
            assert_eq!(x[obs.clone()], y[obs], "window at age {} differs", 30 + i);
        }
    }

    /// The file of `save` rewritten as format 1: no log_prob word per slot.
    /// A file of this build (without acting states) rewritten in an older
    /// `format`: 2 has no state width after the metadata, 1 no log_prob
    /// either.
    fn as_old_format(v3: &[u8], format: u32) -> Vec<u8> {
        let meta_len = u64::from_le_bytes(v3[8..16].try_into().unwrap()) as usize;
        let mut meta = crate::meta_codec::decode(&v3[16..16 + meta_len]).unwrap();
        assert_eq!(&v3[16 + meta_len..20 + meta_len], &[0; 4], "no acting state");
        meta.format = format;
        let m = crate::meta_codec::encode(&meta);
        let mut out = MAGIC.to_vec();
        out.extend((m.len() as u64).to_le_bytes());
        out.extend(&m);
        let head = 4 * (meta.dims.obs + meta.dims.act) + 4;
        let per = head + 4 + 16;
        for rec in v3[20 + meta_len..v3.len() - 4].chunks_exact(per) {
            out.extend(&rec[..head]);
            if format >= 2 {
                out.extend(&rec[head..head + 4]);
            }
            out.extend(&rec[head + 4..]);
        }
        let crc = crc32fast::hash(&out);
        out.extend(crc.to_le_bytes());
        out
    }

    #[test]
    fn log_probs_round_trip_and_format_1_and_2_files_still_load() {
        let mut s = SequenceStore::new(50, Dims { obs: 3, act: 1 });
        for step in 0..=9u64 {
            let mut h = crate::store::tests::header(0, 0, 0, step, 9);
            h.log_prob = -(step as f32) - 0.5;
            s.insert(&h, &[0.0, 0.0, step as f32], &[0.1]);
        }
        let p = temp("logp.ckpt");
        save(&p, &s, LimiterState::default(), [0; 4], "").unwrap();
        let r = load(&p, None, None).unwrap();
        assert_eq!(r.store.log_prob[..10], s.log_prob[..10]);
        assert_eq!(r.store.log_prob[3], -3.5);
        let v2 = temp("logp-v2.ckpt");
        std::fs::write(&v2, as_old_format(&std::fs::read(&p).unwrap(), 2)).unwrap();
        let two = load(&v2, None, None).unwrap();
        assert_eq!((two.store.log_prob[..10].to_vec(), two.store.state_dim()), (s.log_prob[..10].to_vec(), 0));
        let v1 = temp("logp-v1.ckpt");
        std::fs::write(&v1, as_old_format(&std::fs::read(&p).unwrap(), 1)).unwrap();
        let old = load(&v1, None, Some(50)).unwrap();
        assert_eq!((old.store.obs.clone(), old.store.flags.clone(), old.store.reward.clone()), (s.obs.clone(), s.flags.clone(), s.reward.clone()));
        // Without a capacity the store holds what the file stores, not what it claims.
        let sized = load(&v1, None, None).unwrap();
        assert_eq!((sized.store.capacity(), sized.capacity), (10, 50));
        assert!(old.store.log_prob.iter().all(|x| *x == 0.0), "format 1 has no log-probabilities: 0");
    }

    #[test]
    fn acting_states_round_trip_and_follow_the_run_width() {
        let mut s = SequenceStore::with_state(20, Dims { obs: 3, act: 1 }, 4);
        for step in 0..=9u64 {
            let h = crate::store::tests::header(0, 0, 0, step, 9);
            s.insert_with_state(&h, &[0.0, 0.0, step as f32], &[0.1], &[step as f32, -1.0, 0.5, 2.0]);
        }
        let p = temp("state.ckpt");
        save(&p, &s, LimiterState::default(), [0; 4], "").unwrap();
        let r = load(&p, None, Some(8)).unwrap();
        // The newest 8 kept, each with its state.
        assert_eq!(r.store.state_dim(), 4);
        for e in r.store.episodes() {
            for &slot in &e.steps {
                let step = r.store.obs_at(slot)[2];
                assert_eq!(r.store.state_at(slot), &[step, -1.0, 0.5, 2.0]);
            }
        }
        // A run of another width gets zeros, one without none.
        let other = r.store.clone().into_state_dim(6);
        assert!(other.state_at(0).iter().all(|x| *x == 0.0) && other.state_at(0).len() == 6);
        assert_eq!(r.store.into_state_dim(0).state_at(0), &[] as &[f32]);
        // A hostile width is a clean error, also in a file with no
        // transitions (where no length check would catch it).
        let empty = temp("state-empty.ckpt");
        save(&empty, &SequenceStore::with_state(20, Dims { obs: 3, act: 1 }, 4), LimiterState::default(), [0; 4], "").unwrap();
        for f in [&p, &empty] {
            let mut bytes = std::fs::read(f).unwrap();
            let meta_len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
            bytes[16 + meta_len..20 + meta_len].copy_from_slice(&u32::MAX.to_le_bytes());
            let n = bytes.len();
            let crc = crc32fast::hash(&bytes[..n - 4]);
            bytes[n - 4..].copy_from_slice(&crc.to_le_bytes());
            std::fs::write(f, &bytes).unwrap();
            let e = load(f, None, None).err().unwrap();
            assert!(matches!(e, CheckpointError::Meta { .. }) && e.to_string().contains("acting state"), "{e}");
        }
    }

    #[test]
    fn a_damaged_checkpoint_falls_back_to_the_previous_one() {
        let p = temp("gen.ckpt");
        let _ = std::fs::remove_file(previous_of(&p));
        let first = filled();
        save_keeping_previous(&p, &first, LimiterState { inserts: 1, samples: 0 }, [0; 4], "first").unwrap();
        let mut second = filled();
        insert_step(&mut second, 0, 0, 9, 9, 9);
        save_keeping_previous(&p, &second, LimiterState { inserts: 2, samples: 0 }, [0; 4], "second").unwrap();
        let (r, why) = load_with_fallback(&p, None, None).unwrap();
        assert_eq!((r.note.as_str(), why), ("second", None));
        // The newest torn: the previous one, and why.
        let good = std::fs::read(&p).unwrap();
        std::fs::write(&p, &good[..good.len() / 2]).unwrap();
        let (r, why) = load_with_fallback(&p, None, None).unwrap();
        assert_eq!((r.note.as_str(), r.limiter.inserts), ("first", 1));
        assert!(why.is_some_and(|w| w.contains("gen.ckpt")));
        // Missing: the previous one too.
        std::fs::remove_file(&p).unwrap();
        assert_eq!(load_with_fallback(&p, None, None).unwrap().0.note, "first");
        // Another network's dims are refused, not skipped.
        std::fs::write(&p, &good).unwrap();
        let e = load_with_fallback(&p, Some(Dims { obs: 9, act: 9 }), None).err().unwrap();
        assert!(matches!(e, CheckpointError::Dims { .. }), "{e}");
        std::fs::remove_file(&p).unwrap();
        std::fs::remove_file(previous_of(&p)).unwrap();
    }

    #[test]
    fn corrupt_truncated_and_foreign_files_are_refused() {
        let s = filled();
        let p = temp("bad.ckpt");
        save(&p, &s, LimiterState::default(), [0; 4], "").unwrap();
        let good = std::fs::read(&p).unwrap();
        // One flipped bit in the arrays.
        let mut b = good.clone();
        let i = b.len() - 40;
        b[i] ^= 0x10;
        std::fs::write(&p, &b).unwrap();
        let e = load(&p, None, None).err().unwrap();
        assert!(matches!(e, CheckpointError::Checksum { .. }), "{e}");
        assert!(e.to_string().contains("corrupt") && e.to_string().contains("bad.ckpt"));
        // Truncated.
        std::fs::write(&p, &good[..good.len() - 100]).unwrap();
        let e = load(&p, None, None).err().unwrap();
        assert!(matches!(e, CheckpointError::Truncated { .. } | CheckpointError::Checksum { .. }), "{e}");
        std::fs::write(&p, &good[..10]).unwrap();
        assert!(matches!(load(&p, None, None), Err(CheckpointError::Truncated { .. })));
        // Not a checkpoint.
        std::fs::write(&p, b"hello world, this is not a checkpoint").unwrap();
        assert!(matches!(load(&p, None, None), Err(CheckpointError::Magic { .. })));
        // Other dims.
        std::fs::write(&p, &good).unwrap();
        let e = load(&p, Some(Dims { obs: 4, act: 1 }), None).err().unwrap();
        assert!(matches!(e, CheckpointError::Dims { .. }), "{e}");
        // Hostile files with a valid CRC (the CRC is fixed up).
        let parts = |b: &[u8]| {
            let meta_len = u64::from_le_bytes(b[8..16].try_into().unwrap()) as usize;
            let meta = crate::meta_codec::decode(&b[16..16 + meta_len]).unwrap();
            (meta, b[16 + meta_len..b.len() - 4].to_vec())
        };
        let assemble = |meta_bytes: &[u8], arrays: &[u8]| {
            let mut f = MAGIC.to_vec();
            f.extend((meta_bytes.len() as u64).to_le_bytes());
            f.extend(meta_bytes);
            f.extend(arrays);
            let crc = crc32fast::hash(&f);
            f.extend(crc.to_le_bytes());
            f
        };
        let encode = crate::meta_codec::encode;
        let (meta, arrays) = parts(&good);
        for (what, m) in [
            ("stored", Meta { stored: usize::MAX / 3, ..meta.clone() }),
            ("dims", Meta { dims: Dims { obs: usize::MAX / 2, act: 7 }, ..meta.clone() }),
        ] {
            std::fs::write(&p, assemble(&encode(&m), &arrays)).unwrap();
            let e = load(&p, None, None).err().unwrap();
            assert!(matches!(e, CheckpointError::Meta { .. }) && e.to_string().contains("overflow"), "{what}: {e}");
        }
        // Dims that fit the arithmetic but not the memory (no transition
        // stored, so no array length gives them away): refused before
        // anything that size is allocated.
        let empty = Meta { stored: 0, dims: Dims { obs: 1 << 40, act: 1 }, ..meta.clone() };
        std::fs::write(&p, assemble(&encode(&empty), &arrays[..4])).unwrap();
        let e = load(&p, None, None).err().unwrap();
        assert!(e.to_string().contains("memory available"), "{e}");
        // A string that claims 2^60 bytes: refused by the decoder's bound,
        // nothing that size allocated.
        let mut m = encode(&Meta { note: "x".into(), ..meta.clone() });
        assert_eq!(&m[m.len() - 2..], &[1, b'x']);
        m.truncate(m.len() - 2);
        m.push(253);
        m.extend((1u64 << 60).to_le_bytes());
        std::fs::write(&p, assemble(&m, &arrays)).unwrap();
        assert!(matches!(load(&p, None, None), Err(CheckpointError::Meta { .. })));
        // Stream links that point back (a cycle) are dropped: the store
        // loads and its episode walk ends.
        let per = arrays.len() / meta.stored;
        let mut cyc = arrays.clone();
        let last = cyc.len() - 4;
        cyc[last..].copy_from_slice(&0u32.to_le_bytes());
        let first_next = per - 4;
        cyc[first_next..per].copy_from_slice(&((meta.stored - 1) as u32).to_le_bytes());
        std::fs::write(&p, assemble(&encode(&meta), &cyc)).unwrap();
        let r = load(&p, None, None).unwrap();
        assert!(r.store.episodes().len() <= meta.stored);
        // No temp file left behind by a good save.
        let dir = p.parent().unwrap();
        let stray: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().starts_with(".bad.ckpt.tmp-")).collect();
        assert!(stray.is_empty(), "{stray:?}");
    }
}
