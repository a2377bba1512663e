//! The insert log beside the replay's checkpoint: every transition stored
//! since the last checkpoint, appended as it is stored and fsynced every
//! `replay.sync_every_ms`, so a transition is durable long before the next
//! checkpoint; actors hear it acknowledged only then.
//!
//! Two generations: `<checkpoint>.wal` (since the newest checkpoint) and
//! `<checkpoint>.wal.prev` (since the one before, the checkpoint's own
//! fallback). Each starts with a marks record (how far every actor's
//! frames were stored when it began), then one record per stored
//! transition with its insert index, so recovery after a crash at any
//! point applies exactly the records the loaded checkpoint lacks.
//!
//! A record: `[len u32][crc32 u32][body]`, little endian. Body kind 1 (a
//! transition): index u64, actor u32, mark sender u64, mark next u64,
//! the transition header's u64 fields (run, episode, step, policy
//! version, stamp, sender, seq), its u32 fields (env, flags, obs, act and
//! state dims), reward and log-prob f32, then obs ++ action ++ state.
//! Kind 2 (marks): count u32, then (sender u64, next u64) per actor id.

use crate::store::SequenceStore;
use proto::transport::Mark;
use proto::wire::TransitionHeader;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const TRANSITION: u8 = 1;
const MARKS: u8 = 2;
/// Bytes of a transition body before its floats.
const FIXED: usize = 1 + 8 + 4 + 8 + 8 + 7 * 8 + 6 * 4 + 2 * 4;
/// The most actor ids a marks record may list (proto's publisher limit).
const MAX_ACTORS: usize = 1 << 16;

/// The log of a checkpoint file.
pub fn log_of(checkpoint: &Path) -> PathBuf {
    suffixed(checkpoint, ".wal")
}

/// The previous generation of a log.
pub fn previous_of(log: &Path) -> PathBuf {
    suffixed(log, ".prev")
}

fn suffixed(p: &Path, suffix: &str) -> PathBuf {
    let mut s = p.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

#[derive(Debug, thiserror::Error)]
pub enum WalError {
    #[error("insert log {path}: {err}")]
    Io { path: PathBuf, err: std::io::Error },
    #[error("insert log {path}, record at byte {offset}: transitions of obs {obs} + action {act} floats, this replay stores obs {want_obs} + action {want_act}: the log belongs to another task (move it away to start without it)")]
    Dims { path: PathBuf, offset: u64, obs: usize, act: usize, want_obs: usize, want_act: usize },
}

/// What recovery found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recovered {
    /// Transitions applied on top of the checkpoint.
    pub applied: u64,
    /// Transitions the checkpoint already held.
    pub skipped: u64,
    /// Transitions neither the checkpoint nor the log holds (the log does
    /// not continue the checkpoint: a fallback to an older one, or a lost
    /// log).
    pub lost: u64,
    /// Bytes at a log's end that are no whole, intact record (a write torn
    /// by the crash; anything after a corrupt record).
    pub torn_bytes: u64,
    /// How far every actor id's frames are stored, per actor id.
    pub marks: Vec<Mark>,
}

/// One decoded record.
enum Record {
    Transition { index: u64, actor: u32, mark: Mark, header: TransitionHeader, floats: Vec<f32> },
    Marks(Vec<Mark>),
}

struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let (a, b) = self.0.split_at_checked(N)?;
        self.0 = b;
        a.try_into().ok()
    }
    fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Option<u64> {
        self.take().map(u64::from_le_bytes)
    }
    fn f32(&mut self) -> Option<f32> {
        self.take().map(f32::from_le_bytes)
    }
}

fn decode(body: &[u8]) -> Option<Record> {
    let mut r = Reader(body);
    match r.u8()? {
        TRANSITION => {
            let (index, actor) = (r.u64()?, r.u32()?);
            let mark = Mark { sender: r.u64()?, next: r.u64()? };
            let mut h = TransitionHeader { run: r.u64()?, episode: r.u64()?, step: r.u64()?, policy_version: r.u64()?, stamp_ns: r.u64()?, sender: r.u64()?, seq: r.u64()?, ..Default::default() };
            (h.env, h.flags, h.obs_dim, h.act_dim, h.state_dim) = (r.u32()?, r.u32()?, r.u32()?, r.u32()?, r.u32()?);
            let _reserved = r.u32()?;
            (h.reward, h.log_prob) = (r.f32()?, r.f32()?);
            h.actor = actor;
            if r.0.len() != 4 * h.payload_len() {
                return None;
            }
            let floats = r.0.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
            Some(Record::Transition { index, actor, mark, header: h, floats })
        }
        MARKS => {
            let n = r.u32()? as usize;
            if n > MAX_ACTORS || r.0.len() != 16 * n {
                return None;
            }
            Some(Record::Marks((0..n).map(|_| Some(Mark { sender: r.u64()?, next: r.u64()? })).collect::<Option<_>>()?))
        }
        _ => None,
    }
}

/// Hands the intact records of one log file to `each` (with their byte
/// offsets), in order; returns the bytes after the last intact record.
/// Nothing is allocated from a length before it is bounded.
fn each_record(path: &Path, max_body: usize, mut each: impl FnMut(u64, Record) -> Result<(), WalError>) -> Result<u64, WalError> {
    let io = |err| WalError::Io { path: path.to_owned(), err };
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(io(e)),
    };
    let size = file.metadata().map_err(io)?.len();
    let mut r = std::io::BufReader::with_capacity(1 << 20, file);
    let mut at = 0u64;
    let mut body = Vec::new();
    loop {
        let mut head = [0u8; 8];
        if size - at < 8 || r.read_exact(&mut head).is_err() {
            break;
        }
        let len = u32::from_le_bytes(head[..4].try_into().unwrap()) as usize;
        let crc = u32::from_le_bytes(head[4..].try_into().unwrap());
        if len > max_body || (len as u64) > size - at - 8 {
            break;
        }
        body.resize(len, 0);
        if r.read_exact(&mut body).is_err() || crc32fast::hash(&body) != crc {
            break;
        }
        let Some(rec) = decode(&body) else { break };
        each(at, rec)?;
        at += 8 + len as u64;
    }
    Ok(size - at)
}

/// Applies the logs of `log` (previous generation first) to `store`, whose
/// checkpoint holds the transitions with insert index below
/// `store.inserted()`; `on_insert` hears every transition applied.
pub fn recover(log: &Path, store: &mut SequenceStore, actors: usize, mut on_insert: impl FnMut()) -> Result<Recovered, WalError> {
    let dims = store.dims();
    let sd = store.state_dim();
    let max_body = (FIXED + 4 * (dims.obs + dims.act + sd.max(1 << 17))).max(5 + 16 * MAX_ACTORS);
    let mut out = Recovered { marks: vec![Mark::default(); actors], ..Default::default() };
    // Indices the log skips (lost) shift the store's count against the log's.
    let mut shift = 0u64;
    for path in [previous_of(log), log.to_owned()] {
        out.torn_bytes += each_record(&path, max_body, |offset, rec| {
            match rec {
                Record::Marks(m) => {
                    for (o, m) in out.marks.iter_mut().zip(m) {
                        *o = m;
                    }
                }
                Record::Transition { index, actor, mark, header, floats } => {
                    let (o, a) = (header.obs_dim as usize, header.act_dim as usize);
                    if (o, a) != (dims.obs, dims.act) {
                        return Err(WalError::Dims { path: path.clone(), offset, obs: o, act: a, want_obs: dims.obs, want_act: dims.act });
                    }
                    if let Some(m) = out.marks.get_mut(actor as usize) {
                        *m = mark;
                    }
                    let next = store.inserted().saturating_add(shift);
                    if index < next {
                        out.skipped += 1;
                        return Ok(());
                    }
                    out.lost = out.lost.saturating_add(index - next);
                    shift = shift.saturating_add(index - next);
                    let (obs, rest) = floats.split_at(o);
                    let (act, state) = rest.split_at(a);
                    let state = if state.len() == sd { state } else { &[] };
                    store.insert_with_state(&header, obs, act, state);
                    on_insert();
                    out.applied += 1;
                }
            }
            Ok(())
        })?;
    }
    Ok(out)
}

/// The open log: appends, periodic fsync, generations.
pub struct Wal {
    path: PathBuf,
    file: BufWriter<std::fs::File>,
    every: Duration,
    last_sync: Instant,
    /// Appended since the last sync.
    unsynced: bool,
    /// Marks of everything appended, and of everything synced.
    written: Vec<Mark>,
    synced: Vec<Mark>,
    bytes: u64,
    /// The first I/O error since the generation began: nothing after it
    /// is acknowledged until a checkpoint starts a new generation.
    failed: Option<String>,
    /// The failure was returned once.
    reported: bool,
    buf: Vec<u8>,
}

impl Wal {
    /// Starts a new generation at `path`: the current log becomes the
    /// previous one, the new one begins with `marks`, fsynced.
    pub fn start(path: &Path, marks: &[Mark], every: Duration) -> Result<Wal, WalError> {
        let io = |err| WalError::Io { path: path.to_owned(), err };
        if path.exists() {
            std::fs::rename(path, previous_of(path)).map_err(io)?;
        }
        let file = std::fs::OpenOptions::new().create(true).write(true).truncate(true).open(path).map_err(io)?;
        let mut w = Wal::on(path, file, marks, every, 0);
        w.buf.push(MARKS);
        w.buf.extend((marks.len() as u32).to_le_bytes());
        for m in marks {
            w.buf.extend(m.sender.to_le_bytes());
            w.buf.extend(m.next.to_le_bytes());
        }
        w.write_buf().map_err(io)?;
        w.file.flush().and_then(|_| w.file.get_ref().sync_data()).map_err(io)?;
        proto::durable::sync_dir(path.parent().unwrap_or(Path::new("."))).map_err(io)?;
        Ok(w)
    }

    /// Goes on with the generation at `path` (appending; created, with
    /// `marks`, when missing), whose records recovery found intact.
    pub fn resume(path: &Path, marks: &[Mark], every: Duration) -> Result<Wal, WalError> {
        if !path.exists() {
            return Wal::start(path, marks, every);
        }
        let io = |err| WalError::Io { path: path.to_owned(), err };
        let file = std::fs::OpenOptions::new().append(true).open(path).map_err(io)?;
        let bytes = file.metadata().map_err(io)?.len();
        Ok(Wal::on(path, file, marks, every, bytes))
    }

    /// A log writing to `file` (`bytes` already in it), everything in it
    /// durable up to `marks`.
    fn on(path: &Path, file: std::fs::File, marks: &[Mark], every: Duration, bytes: u64) -> Wal {
        Wal {
            path: path.to_owned(),
            file: BufWriter::with_capacity(1 << 20, file),
            every,
            last_sync: Instant::now(),
            unsynced: false,
            written: marks.to_vec(),
            synced: marks.to_vec(),
            bytes,
            failed: None,
            reported: false,
            buf: Vec::new(),
        }
    }

    fn write_buf(&mut self) -> std::io::Result<()> {
        let crc = crc32fast::hash(&self.buf);
        self.file.write_all(&(self.buf.len() as u32).to_le_bytes())?;
        self.file.write_all(&crc.to_le_bytes())?;
        self.file.write_all(&self.buf)?;
        self.bytes += 8 + self.buf.len() as u64;
        Ok(())
    }

    /// Logs one stored transition (insert `index`; `mark` is its sender's
    /// mark once it is stored).
    pub fn append(&mut self, index: u64, mark: Mark, h: &TransitionHeader, obs: &[f32], act: &[f32], state: &[f32]) {
        if self.failed.is_some() {
            return;
        }
        let b = &mut self.buf;
        b.clear();
        b.push(TRANSITION);
        b.extend(index.to_le_bytes());
        b.extend(h.actor.to_le_bytes());
        b.extend(mark.sender.to_le_bytes());
        b.extend(mark.next.to_le_bytes());
        for x in [h.run, h.episode, h.step, h.policy_version, h.stamp_ns, h.sender, h.seq] {
            b.extend(x.to_le_bytes());
        }
        for x in [h.env, h.flags, obs.len() as u32, act.len() as u32, state.len() as u32, 0] {
            b.extend(x.to_le_bytes());
        }
        b.extend(h.reward.to_le_bytes());
        b.extend(h.log_prob.to_le_bytes());
        for x in obs.iter().chain(act).chain(state) {
            b.extend(x.to_le_bytes());
        }
        if let Err(e) = self.write_buf() {
            self.failed = Some(e.to_string());
            return;
        }
        if let Some(m) = self.written.get_mut(h.actor as usize) {
            *m = mark;
        }
        self.unsynced = true;
    }

    /// Fsyncs when due; returns the marks now durable when they moved. A
    /// failure is returned once; the log then acknowledges nothing more.
    pub fn sync_if_due(&mut self) -> Result<Option<&[Mark]>, String> {
        if self.failed.is_some() {
            return if std::mem::replace(&mut self.reported, true) { Ok(None) } else { Err(self.failed.clone().unwrap_or_default()) };
        }
        if !self.unsynced || self.last_sync.elapsed() < self.every {
            return Ok(None);
        }
        self.sync().map(|_| Some(&self.synced[..]))
    }

    /// Writes out and fsyncs what was appended (a failure is returned
    /// once, as by [`Self::sync_if_due`]).
    pub fn sync(&mut self) -> Result<(), String> {
        if self.failed.is_some() {
            return if std::mem::replace(&mut self.reported, true) { Ok(()) } else { Err(self.failed.clone().unwrap_or_default()) };
        }
        if let Err(e) = self.file.flush().and_then(|_| self.file.get_ref().sync_data()) {
            self.failed = Some(e.to_string());
            self.reported = true;
            return Err(e.to_string());
        }
        self.last_sync = Instant::now();
        self.unsynced = false;
        self.synced.clone_from(&self.written);
        Ok(())
    }

    /// Marks of everything synced.
    pub fn durable(&self) -> &[Mark] {
        &self.synced
    }

    /// Marks of everything appended.
    pub fn written(&self) -> &[Mark] {
        &self.written
    }

    /// Bytes in this generation.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::{header, obs_of};
    use crate::store::Dims;

    const DIMS: Dims = Dims { obs: 3, act: 1 };

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tcl-wal-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Stores step `step` of actor 0's episode 0 and logs it (frame = step).
    fn store_step(s: &mut SequenceStore, w: &mut Wal, step: u64) {
        let h = header(0, 0, 0, step, 1000);
        let (obs, act) = (obs_of(0, 0, 0, step), [step as f32]);
        let index = s.inserted();
        s.insert(&h, &obs, &act);
        w.append(index, Mark { sender: h.sender, next: step + 1 }, &h, &obs, &act, &[]);
    }

    /// A new generation at `log` with steps `steps` stored into `live`, synced.
    fn logged(log: &Path, marks: &[Mark], steps: std::ops::Range<u64>, live: &mut SequenceStore) -> Wal {
        let mut w = Wal::start(log, marks, Duration::ZERO).unwrap();
        for step in steps {
            store_step(live, &mut w, step);
        }
        w.sync().unwrap();
        w
    }

    fn steps(s: &SequenceStore) -> Vec<u64> {
        let mut v: Vec<u64> = (0..s.len()).map(|slot| s.obs_at(slot)[2] as u64).collect();
        v.sort();
        v
    }

    #[test]
    fn recovery_adds_exactly_what_the_checkpoint_lacks() {
        let d = dir("exact");
        let log = d.join("replay.ckpt.wal");
        let mut live = SequenceStore::new(100, DIMS);
        let mut w = Wal::start(&log, &[Mark::default(); 2], Duration::ZERO).unwrap();
        for step in 0..5 {
            store_step(&mut live, &mut w, step);
        }
        // The checkpoint: the first 5. Then a new generation and 5 more, 3 synced.
        let mut ckpt = SequenceStore::new(100, DIMS);
        for step in 0..5 {
            let h = header(0, 0, 0, step, 1000);
            ckpt.insert(&h, &obs_of(0, 0, 0, step), &[step as f32]);
        }
        w.sync().unwrap();
        drop(w);
        let mut w = Wal::start(&log, &[Mark { sender: 1, next: 5 }], Duration::ZERO).unwrap();
        for step in 5..8 {
            store_step(&mut live, &mut w, step);
        }
        assert_eq!(w.sync_if_due().unwrap().unwrap()[0], Mark { sender: 1, next: 8 });
        // Unsynced appends stay in the writer's buffer: a kill -9 loses them.
        for step in 8..10 {
            store_step(&mut live, &mut w, step);
        }
        std::mem::forget(w);
        let mut inserts = 0;
        let rec = recover(&log, &mut ckpt, 2, || inserts += 1).unwrap();
        assert_eq!((rec.applied, rec.skipped, rec.lost, rec.torn_bytes), (3, 5, 0, 0), "{rec:?}");
        assert_eq!(inserts, 3);
        assert_eq!(steps(&ckpt), (0..8).collect::<Vec<_>>());
        assert_eq!(rec.marks[0], Mark { sender: 1, next: 8 }, "as far as the log holds");
        assert_eq!(ckpt.inserted(), 8);
        // Recovering from the previous checkpoint (empty) takes both generations.
        let mut empty = SequenceStore::new(100, DIMS);
        let rec = recover(&log, &mut empty, 2, || {}).unwrap();
        assert_eq!((rec.applied, rec.skipped, rec.lost), (8, 0, 0));
        assert_eq!(steps(&empty), (0..8).collect::<Vec<_>>());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_torn_or_corrupt_tail_is_cut_and_counted_and_a_missing_generation_is_lost() {
        let d = dir("torn");
        let log = d.join("r.wal");
        let mut live = SequenceStore::new(100, DIMS);
        drop(logged(&log, &[Mark::default()], 0..4, &mut live));
        let full = std::fs::read(&log).unwrap();
        let per = (full.len() - (8 + 1 + 4 + 16)) / 4;
        // Half a record at the end (a write torn by the crash).
        std::fs::write(&log, &full[..full.len() - per / 2]).unwrap();
        let mut s = SequenceStore::new(100, DIMS);
        let rec = recover(&log, &mut s, 1, || {}).unwrap();
        assert_eq!((rec.applied, rec.torn_bytes), (3, (per - per / 2) as u64));
        // A flipped byte in the second record: it and everything after are cut.
        let mut bad = full.clone();
        bad[8 + 1 + 4 + 16 + per + 40] ^= 0x55;
        std::fs::write(&log, &bad).unwrap();
        let mut s = SequenceStore::new(100, DIMS);
        let rec = recover(&log, &mut s, 1, || {}).unwrap();
        assert_eq!(rec.applied, 1);
        assert_eq!(rec.torn_bytes, 3 * per as u64);
        // A hostile length is refused before anything is allocated for it.
        let mut huge = full[..8 + 1 + 4 + 16].to_vec();
        huge.extend(u32::MAX.to_le_bytes());
        huge.extend([0u8; 12]);
        std::fs::write(&log, &huge).unwrap();
        let rec = recover(&log, &mut SequenceStore::new(100, DIMS), 1, || {}).unwrap();
        assert_eq!((rec.applied, rec.torn_bytes), (0, 16));
        // A checkpoint ahead of a log that starts later: the gap is lost, counted.
        std::fs::write(&log, &full).unwrap();
        let mut s = SequenceStore::new(100, DIMS);
        let h = header(7, 0, 0, 0, 10);
        s.insert(&h, &obs_of(7, 0, 0, 0), &[0.0]);
        let rec = recover(&log, &mut s, 1, || {}).unwrap();
        assert_eq!((rec.skipped, rec.applied), (1, 3));
        // The log's generation starts at 0 and this store already held 1: no loss.
        assert_eq!(rec.lost, 0);
        let mut w = Wal::start(&log, &[Mark::default()], Duration::ZERO).unwrap();
        let h = header(0, 0, 0, 9, 1000);
        w.append(50, Mark { sender: 1, next: 10 }, &h, &obs_of(0, 0, 0, 9), &[9.0], &[]);
        w.sync().unwrap();
        std::fs::remove_file(previous_of(&log)).unwrap();
        let mut s = SequenceStore::new(100, DIMS);
        let rec = recover(&log, &mut s, 1, || {}).unwrap();
        assert_eq!((rec.applied, rec.lost), (1, 50), "the log does not continue the checkpoint");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_restart_that_restores_nothing_goes_on_in_the_current_generation() {
        let d = dir("resume");
        let log = d.join("r.wal");
        let mut live = SequenceStore::new(100, DIMS);
        drop(logged(&log, &[Mark::default()], 0..3, &mut live));
        // A checkpoint at 3, a new generation, 2 more, then a restart that
        // found nothing to apply: it appends to the same generation.
        drop(logged(&log, &[Mark { sender: 1, next: 3 }], 3..5, &mut live));
        let mut w = Wal::resume(&log, &[Mark { sender: 1, next: 5 }], Duration::ZERO).unwrap();
        store_step(&mut live, &mut w, 5);
        w.sync().unwrap();
        // Falling back to a checkpoint before all of it still loses nothing.
        let mut s = SequenceStore::new(100, DIMS);
        let rec = recover(&log, &mut s, 1, || {}).unwrap();
        assert_eq!((rec.applied, rec.lost, rec.torn_bytes), (6, 0, 0));
        assert_eq!(steps(&s), (0..6).collect::<Vec<_>>());
        assert_eq!(rec.marks[0], Mark { sender: 1, next: 6 });
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_log_of_another_task_is_an_error_naming_it() {
        let d = dir("dims");
        let log = d.join("r.wal");
        let mut live = SequenceStore::new(100, DIMS);
        let mut w = Wal::start(&log, &[], Duration::ZERO).unwrap();
        store_step(&mut live, &mut w, 0);
        w.sync().unwrap();
        let mut other = SequenceStore::new(100, Dims { obs: 5, act: 1 });
        let e = recover(&log, &mut other, 1, || {}).unwrap_err().to_string();
        assert!(e.contains("r.wal") && e.contains("obs 3") && e.contains("obs 5"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
