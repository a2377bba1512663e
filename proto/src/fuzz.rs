//! Entry points of the fuzz targets (`fuzz/`, run with cargo-fuzz) and of
//! the corpus tests that replay `fuzz/corpus/<target>/` in the suite. Each
//! takes arbitrary bytes and must return without a panic, a hang or an
//! allocation beyond its bounds.

use crate::transport::receipts::{Admit, Mark, Receipts};
use crate::wire::{self, FrameHeader, FrameShape};

/// Floats of a frame payload the target reads at most (iceoryx2 bounds
/// a real payload by its slice length).
const MAX_FLOATS: usize = 1 << 20;

/// A `transitions` frame off the wire (header bytes, then payload floats)
/// through the replay's ingest rules: frame and record checks, receipts.
pub fn frame(data: &[u8]) {
    let size = std::mem::size_of::<FrameHeader>();
    let Some((head, rest)) = data.split_at_checked(size) else { return };
    // SAFETY: FrameHeader is repr(C) of integers only: any bytes are a value.
    let h: FrameHeader = unsafe { std::ptr::read_unaligned(head.as_ptr().cast()) };
    let payload: Vec<f32> = rest.chunks_exact(4).take(MAX_FLOATS).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    // Half the inputs pass the run check, so the rest of the path is reached.
    let run = if h.count & 1 == 0 { h.run } else { 0x5eed };
    let shape = FrameShape { run, obs_dim: 3, act_dim: 1, state_dim: (h.state_dim & 2), max_actors: 4 };
    let checked = wire::check_frame(&h, &payload, &shape);
    if crate::transport::transitions_unindexed(&checked, h.actor, shape.max_actors) {
        return;
    }
    let mut r = Receipts::durable(h.replay, 4, &[Mark { sender: h.sender, next: h.seq / 2 }]);
    for _ in 0..2 {
        if r.admit(&h) != Admit::Take {
            continue;
        }
        if checked.is_err() {
            r.settle(h.actor, h.sender, h.seq);
            continue;
        }
        let one = wire::record_len(h.obs_dim as usize, h.act_dim as usize, h.state_dim as usize);
        for rec in payload.chunks_exact(one) {
            let (t, obs, act, state) = wire::split_record(&h, rec);
            let _ = wire::check_record(&t, obs, act, state);
        }
        r.acknowledge(&[Mark { sender: h.sender, next: h.seq }]);
    }
    let _ = r.board();
}

/// A snapshot or batch header off the wire (first byte: which; then the
/// header's bytes, then the payload's length as u32) through the
/// subscriber's checks; a batch that passes is split into its arrays.
pub fn headers(data: &[u8]) {
    use crate::transport::{check_batch, check_snapshot};
    use crate::wire::{BatchHeader, BatchLayout, ParamsHeader};
    let Some((&kind, rest)) = data.split_first() else { return };
    if kind & 1 == 0 {
        let Some(h) = read_header::<ParamsHeader>(rest) else { return };
        let len = payload_len::<ParamsHeader>(rest);
        // Half the inputs carry the expected hash, so the length check is reached.
        let hash = if kind & 2 == 0 { h.layout_hash } else { 0x1a70 };
        let _ = check_snapshot(&h, len, hash, 5489);
    } else {
        let Some(h) = read_header::<BatchHeader>(rest) else { return };
        let want = BatchLayout { n: 8, t: 5, obs_dim: 2, act_dim: 1, state_dim: if kind & 2 == 0 { 0 } else { 64 } };
        let len = payload_len::<BatchHeader>(rest).min(MAX_FLOATS);
        if check_batch(&h, len, &want).is_ok() {
            let payload = vec![0f32; len];
            let _ = want.view(&payload).expect("a checked batch splits");
        }
    }
}

/// A `repr(C)` header of integers from the first bytes of `data`.
fn read_header<H: Copy>(data: &[u8]) -> Option<H> {
    let head = data.get(..std::mem::size_of::<H>())?;
    // SAFETY: only called with repr(C) headers of integers: any bytes are a value.
    Some(unsafe { std::ptr::read_unaligned(head.as_ptr().cast()) })
}

/// The u32 after a header in `data` (0 when absent).
fn payload_len<H>(data: &[u8]) -> usize {
    let at = std::mem::size_of::<H>();
    data.get(at..at + 4).map_or(0, |b| u32::from_le_bytes(b.try_into().unwrap()) as usize)
}

/// A run config (TOML text): parsed and validated.
pub fn config(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = crate::Config::from_toml(text, std::path::Path::new("fuzz.toml"));
    }
}

/// Hands every input of the committed corpus `fuzz/corpus/<target>/` to
/// `f` (the suite's replay of the fuzz targets); panics when there is none.
pub fn each_corpus_input(target: &str, mut f: impl FnMut(&[u8])) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus").join(target);
    let files: Vec<_> = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())).flatten().map(|e| e.path()).collect();
    assert!(!files.is_empty(), "{} is empty", dir.display());
    for p in files {
        f(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())));
    }
}
