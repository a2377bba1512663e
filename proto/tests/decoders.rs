//! proto's decoders against arbitrary bytes: `transitions` frames through
//! the replay's ingest rules, and configs; a seeded sweep of random and
//! mutated frames, then the fuzz corpus (`fuzz/corpus/{frame,headers,config}`).

use proto::rng::Rng;
use proto::wire::FrameHeader;
use std::path::Path;

/// A valid frame of `count` records of obs 3 + action 1 (as bytes).
fn frame_bytes(count: u32, seq: u64) -> Vec<u8> {
    let h = FrameHeader { run: 99, sender: 5, seq, actor: 1, count, obs_dim: 3, act_dim: 1, state_dim: 0, replay: 3, ..Default::default() };
    // SAFETY: FrameHeader is repr(C) of integers.
    let head = unsafe { std::slice::from_raw_parts((&h as *const FrameHeader).cast::<u8>(), std::mem::size_of::<FrameHeader>()) };
    let mut b = head.to_vec();
    for i in 0..count as usize * proto::wire::record_len(3, 1, 0) {
        b.extend((i as f32 * 0.25).to_le_bytes());
    }
    b
}

#[test]
fn random_and_mutated_frames_are_checked_without_a_panic() {
    let mut rng = Rng::seed_from(17);
    let good = frame_bytes(2, 4);
    proto::fuzz::frame(&good);
    for _ in 0..20_000 {
        let mut b = good.clone();
        for _ in 0..1 + (rng.next_u64() % 4) {
            let i = (rng.next_u64() as usize) % b.len();
            b[i] = rng.next_u64() as u8;
        }
        let cut = (rng.next_u64() as usize) % (b.len() + 1);
        proto::fuzz::frame(&b[..cut.max(b.len() * (rng.next_u64() % 2) as usize)]);
    }
    // Extreme header values: sequence numbers at the end of the range, huge counts and dims.
    for (seq, count, dim) in [(u64::MAX, 1, 3), (u64::MAX - 1, u32::MAX, u32::MAX), (0, u32::MAX / 14, 3)] {
        let mut b = frame_bytes(1, seq);
        b[36..40].copy_from_slice(&count.to_le_bytes());
        b[40..44].copy_from_slice(&dim.to_le_bytes());
        proto::fuzz::frame(&b);
    }
    if let Some(out) = std::env::var_os("TCL_WRITE_SEEDS") {
        std::fs::write(Path::new(&out).join("frame-seed"), &good).unwrap();
    }
    proto::fuzz::each_corpus_input("frame", proto::fuzz::frame);
}

#[test]
fn mutated_configs_are_refused_or_accepted_without_a_panic() {
    let good = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/configs/pen-touch/td3-tcl.toml")).unwrap();
    proto::fuzz::config(good.as_bytes());
    let mut rng = Rng::seed_from(3);
    let bytes = good.as_bytes();
    for _ in 0..300 {
        let mut b = bytes.to_vec();
        let i = (rng.next_u64() as usize) % b.len();
        b[i] = b"=[]\"'0.9e-+x\n#"[(rng.next_u64() % 14) as usize];
        proto::fuzz::config(&b);
    }
    proto::fuzz::each_corpus_input("config", proto::fuzz::config);
}

/// The bytes of a `repr(C)` header of integers.
fn bytes_of<H>(h: &H) -> Vec<u8> {
    // SAFETY: only called with repr(C) headers of integers.
    unsafe { std::slice::from_raw_parts((h as *const H).cast::<u8>(), std::mem::size_of::<H>()) }.to_vec()
}

#[test]
fn mutated_snapshot_and_batch_headers_are_checked_without_a_panic() {
    use proto::transport::{check_batch, check_snapshot};
    use proto::wire::{BatchHeader, BatchLayout, ParamsHeader};
    let p = ParamsHeader { version: 3, layout_hash: 0xabc, len: 5489, updates: 10, stamp_ns: 1 };
    assert!(check_snapshot(&p, 5489, 0xabc, 5489).is_ok());
    assert!(check_snapshot(&p, 5489, 0xabd, 5489).is_err() && check_snapshot(&ParamsHeader { len: 5488, ..p }, 5489, 0xabc, 5489).is_err());
    let want = BatchLayout { n: 8, t: 5, obs_dim: 2, act_dim: 1, state_dim: 0 };
    let b = BatchHeader { seq: 1, inserted: 100, n: 8, t: 5, obs_dim: 2, act_dim: 1, burn_in: 0, state_dim: 0 };
    assert!(check_batch(&b, want.len(), &want).is_ok());
    let hostile = BatchHeader { n: u32::MAX, t: u32::MAX, obs_dim: u32::MAX, ..b };
    assert!(check_batch(&hostile, want.len(), &want).is_err(), "sizes are compared, never multiplied");
    let seed = |kind: u8, head: Vec<u8>, len: usize| [vec![kind], head, (len as u32).to_le_bytes().to_vec()].concat();
    let seeds = [seed(0, bytes_of(&p), 5489), seed(1, bytes_of(&b), want.len())];
    let mut rng = Rng::seed_from(29);
    for s in &seeds {
        proto::fuzz::headers(s);
        for _ in 0..10_000 {
            let mut m = s.clone();
            for _ in 0..1 + (rng.next_u64() % 3) {
                let i = (rng.next_u64() as usize) % m.len();
                m[i] = rng.next_u64() as u8;
            }
            proto::fuzz::headers(&m[..(rng.next_u64() as usize) % (m.len() + 1)]);
            proto::fuzz::headers(&m);
        }
    }
    if let Some(out) = std::env::var_os("TCL_WRITE_SEEDS") {
        for (k, s) in seeds.iter().enumerate() {
            std::fs::write(Path::new(&out).join(format!("headers-seed-{k}")), s).unwrap();
        }
    }
    proto::fuzz::each_corpus_input("headers", proto::fuzz::headers);
}
