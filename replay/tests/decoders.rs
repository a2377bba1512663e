//! The replay's file decoders against damaged and hostile bytes: every
//! single-byte change and every truncation of a small checkpoint (with its
//! CRC fixed up, so the decoder proper is reached) and of a small insert log
//! is refused with an error or loaded, never a panic; and the fuzz corpus
//! (`fuzz/corpus/{checkpoint,wal}`) replays the same way.

use proto::transport::Mark;
use proto::wire::{flags, TransitionHeader};
use replay::{checkpoint, wal, Dims, SequenceStore};
use std::path::{Path, PathBuf};
use std::time::Duration;

const DIMS: Dims = Dims { obs: 3, act: 1 };

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tcl-decoders-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Two streams of a 4-step episode each (with final observations).
fn transitions() -> Vec<TransitionHeader> {
    let mut v = Vec::new();
    for step in 0..=4u64 {
        for actor in 0..2u32 {
            let f = match step {
                0 => flags::FIRST,
                3 => flags::TRUNCATED,
                4 => flags::FINAL_OBS,
                _ => 0,
            };
            v.push(TransitionHeader { actor, sender: 7 + actor as u64, step, seq: step, flags: f, reward: step as f32, obs_dim: 3, act_dim: 1, ..Default::default() });
        }
    }
    v
}

fn obs(h: &TransitionHeader) -> [f32; 3] {
    [h.actor as f32, 0.0, h.step as f32]
}


#[test]
fn every_damaged_byte_of_a_checkpoint_is_an_error_or_a_load_never_a_panic() {
    let d = dir("ckpt");
    let path = d.join("r.ckpt");
    let mut s = SequenceStore::new(16, DIMS);
    for h in transitions() {
        s.insert(&h, &obs(&h), &[0.5]);
    }
    checkpoint::save(&path, &s, Default::default(), [1, 2, 3, 4], "test").unwrap();
    let good = std::fs::read(&path).unwrap();
    let back = checkpoint::decode(&good, &path, None, None).unwrap();
    assert_eq!(back.store.len(), 10);
    let fixed = |mut b: Vec<u8>| {
        let n = b.len();
        if n >= 4 {
            let crc = crc32fast::hash(&b[..n - 4]);
            b[n - 4..].copy_from_slice(&crc.to_le_bytes());
        }
        b
    };
    let (mut refused, mut loaded) = (0, 0);
    for i in 0..good.len() {
        for x in [0x01u8, 0x80, 0xff] {
            let mut b = good.clone();
            b[i] ^= x;
            for bytes in [b.clone(), fixed(b)] {
                match checkpoint::decode(&bytes, &path, None, None) {
                    Ok(r) => {
                        loaded += 1;
                        assert!(r.store.len() <= 10 && r.store.capacity() <= 16, "allocated on the file's word");
                        let _ = r.store.episodes();
                    }
                    Err(_) => refused += 1,
                }
            }
        }
    }
    for n in 0..good.len() {
        assert!(checkpoint::decode(&good[..n], &path, None, None).is_err(), "a truncation at {n} loaded");
    }
    // Without the fix-up every change is caught by the CRC.
    assert!(refused >= 3 * good.len(), "{refused} refused, {loaded} loaded");
    if let Some(out) = std::env::var_os("TCL_WRITE_SEEDS") {
        std::fs::write(Path::new(&out).join("checkpoint-seed"), &good).unwrap();
    }
    proto::fuzz::each_corpus_input("checkpoint", replay::fuzz::checkpoint);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn every_damaged_byte_of_an_insert_log_is_cut_or_refused_never_a_panic() {
    let d = dir("wal");
    let log = d.join("r.wal");
    let mut w = wal::Wal::start(&log, &[Mark::default(); 2], Duration::ZERO).unwrap();
    for (i, h) in transitions().iter().enumerate() {
        w.append(i as u64, Mark { sender: h.sender, next: h.seq + 1 }, h, &obs(h), &[0.5], &[]);
    }
    w.sync().unwrap();
    drop(w);
    let good = std::fs::read(&log).unwrap();
    for i in 0..good.len() {
        for x in [0x01u8, 0x80, 0xff] {
            let mut b = good.clone();
            b[i] ^= x;
            std::fs::write(&log, &b).unwrap();
            let mut s = SequenceStore::new(16, DIMS);
            if let Ok(r) = wal::recover(&log, &mut s, 2, || {}) {
                assert!(r.applied <= 10 && s.len() <= 10);
                assert!(r.applied < 10 || r.torn_bytes == 0);
            }
        }
    }
    for n in 0..good.len() {
        std::fs::write(&log, &good[..n]).unwrap();
        let mut s = SequenceStore::new(16, DIMS);
        let r = wal::recover(&log, &mut s, 2, || {}).unwrap();
        assert_eq!(r.torn_bytes, n as u64 - consumed(&good, n), "truncated at {n}");
    }
    if let Some(out) = std::env::var_os("TCL_WRITE_SEEDS") {
        std::fs::write(Path::new(&out).join("wal-seed"), &good).unwrap();
    }
    proto::fuzz::each_corpus_input("wal", replay::fuzz::wal);
    std::fs::remove_dir_all(&d).unwrap();
}

/// Bytes of the whole records within the first `n` bytes of a log.
fn consumed(log: &[u8], n: usize) -> u64 {
    let mut at = 0usize;
    while at + 8 <= n {
        let len = u32::from_le_bytes(log[at..at + 4].try_into().unwrap()) as usize;
        if at + 8 + len > n {
            break;
        }
        at += 8 + len;
    }
    at as u64
}
