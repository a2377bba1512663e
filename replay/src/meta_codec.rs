//! The checkpoint metadata's bytes, written and read field by field with
//! every length bounded by the bytes that remain.
//!
//! The layout is the one formats 1 to 3 have always had (bincode 2's
//! standard configuration), so every existing file still loads:
//!
//! - an unsigned integer below 251 is one byte; otherwise a tag byte, then
//!   little-endian: 251 and 2 bytes, 252 and 4, 253 and 8;
//! - a string is its length (as above) then its UTF-8 bytes; a list is its
//!   length then its items; a fixed array is its items; a struct its fields
//!   in declaration order.
//!
//! A decoder error names the field; nothing is allocated beyond what the
//! input holds.

use crate::checkpoint::Meta;
use crate::limiter::LimiterState;
use crate::store::{Dims, StreamTail};

/// The bytes of `m`.
pub fn encode(m: &Meta) -> Vec<u8> {
    let mut w = Vec::with_capacity(64 + m.note.len() + m.tails.len() * 24);
    uint(&mut w, m.format as u64);
    uint(&mut w, m.dims.obs as u64);
    uint(&mut w, m.dims.act as u64);
    uint(&mut w, m.capacity as u64);
    uint(&mut w, m.written);
    uint(&mut w, m.stored as u64);
    uint(&mut w, m.breaks);
    uint(&mut w, m.limiter.inserts);
    uint(&mut w, m.limiter.samples);
    for x in m.rng {
        uint(&mut w, x);
    }
    uint(&mut w, m.tails.len() as u64);
    for t in &m.tails {
        for x in [t.actor as u64, t.env as u64, t.slot as u64, t.generation, t.sender, t.episode, t.step, t.inserted] {
            uint(&mut w, x);
        }
    }
    uint(&mut w, m.note.len() as u64);
    w.extend_from_slice(m.note.as_bytes());
    w
}

/// Reads a [`Meta`] that fills `bytes` exactly.
pub fn decode(bytes: &[u8]) -> Result<Meta, String> {
    let mut r = Reader { bytes, at: 0 };
    let format = r.u32("format")?;
    let dims = Dims { obs: r.usize("dims.obs")?, act: r.usize("dims.act")? };
    let capacity = r.usize("capacity")?;
    let written = r.u64("written")?;
    let stored = r.usize("stored")?;
    let breaks = r.u64("breaks")?;
    let limiter = LimiterState { inserts: r.u64("limiter.inserts")?, samples: r.u64("limiter.samples")? };
    let mut rng = [0u64; 4];
    for x in &mut rng {
        *x = r.u64("rng")?;
    }
    // A tail is at least 8 bytes (one per field).
    let n = r.len("tails", 8)?;
    let mut tails = Vec::with_capacity(n);
    for _ in 0..n {
        tails.push(StreamTail {
            actor: r.u32("tails.actor")?,
            env: r.u32("tails.env")?,
            slot: r.u32("tails.slot")?,
            generation: r.u64("tails.generation")?,
            sender: r.u64("tails.sender")?,
            episode: r.u64("tails.episode")?,
            step: r.u64("tails.step")?,
            inserted: r.u64("tails.inserted")?,
        });
    }
    let n = r.len("note", 1)?;
    let note = std::str::from_utf8(r.take(n, "note")?).map_err(|e| format!("note: not UTF-8 ({e})"))?.to_owned();
    if r.at != bytes.len() {
        return Err(format!("{} bytes after the last field", bytes.len() - r.at));
    }
    Ok(Meta { format, dims, capacity, written, stored, breaks, limiter, rng, tails, note })
}

fn uint(w: &mut Vec<u8>, x: u64) {
    if x < 251 {
        w.push(x as u8);
    } else if x <= u16::MAX as u64 {
        w.push(251);
        w.extend_from_slice(&(x as u16).to_le_bytes());
    } else if x <= u32::MAX as u64 {
        w.push(252);
        w.extend_from_slice(&(x as u32).to_le_bytes());
    } else {
        w.push(253);
        w.extend_from_slice(&x.to_le_bytes());
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or_else(|| format!("{what}: the metadata ends inside it (byte {})", self.at))?;
        let b = &self.bytes[self.at..end];
        self.at = end;
        Ok(b)
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let tag = self.take(1, what)?[0];
        let wide = |b: &[u8]| b.iter().rev().fold(0u64, |x, &y| (x << 8) | y as u64);
        Ok(match tag {
            0..=250 => tag as u64,
            251 => wide(self.take(2, what)?),
            252 => wide(self.take(4, what)?),
            253 => wide(self.take(8, what)?),
            _ => return Err(format!("{what}: integer tag {tag} (a 128-bit or invalid integer)")),
        })
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let x = self.u64(what)?;
        u32::try_from(x).map_err(|_| format!("{what}: {x} does not fit 32 bits"))
    }

    fn usize(&mut self, what: &str) -> Result<usize, String> {
        let x = self.u64(what)?;
        usize::try_from(x).map_err(|_| format!("{what}: {x} does not fit this machine's word"))
    }

    /// A length of items of at least `min_item` bytes each: never more than
    /// the remaining bytes could hold.
    fn len(&mut self, what: &str, min_item: usize) -> Result<usize, String> {
        let n = self.u64(what)?;
        let room = (self.bytes.len() - self.at) / min_item;
        if n > room as u64 {
            return Err(format!("{what}: {n} items claimed, the {} bytes left hold at most {room}", self.bytes.len() - self.at));
        }
        Ok(n as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta() -> Meta {
        Meta {
            format: 3,
            dims: Dims { obs: 51, act: 24 },
            capacity: 1_000_000,
            written: u32::MAX as u64 + 7,
            stored: 300,
            breaks: 250,
            limiter: LimiterState { inserts: 65_535, samples: 65_536 },
            rng: [0, 250, 251, u64::MAX],
            tails: vec![
                StreamTail { actor: 1, env: 0, slot: u32::MAX, generation: 9, sender: 0xdead_beef_0bad_cafe, episode: 3, step: 99, inserted: 400 },
                StreamTail::default(),
            ],
            note: "pen-touch, run ä".into(),
        }
    }

    #[test]
    fn the_bytes_are_bincode_standard_so_old_files_load() {
        let m = meta();
        let ours = encode(&m);
        let theirs = bincode::serde::encode_to_vec(&m, bincode::config::standard()).unwrap();
        assert_eq!(ours, theirs);
        assert_eq!(decode(&theirs).unwrap(), m);
    }

    #[test]
    fn every_truncation_and_a_trailing_byte_are_refused_by_name() {
        let b = encode(&meta());
        for n in 0..b.len() {
            let e = decode(&b[..n]).unwrap_err();
            assert!(e.contains("ends inside") || e.contains("items claimed"), "{n}: {e}");
        }
        let mut long = b.clone();
        long.push(0);
        assert!(decode(&long).unwrap_err().contains("after the last field"));
    }

    #[test]
    fn hostile_lengths_and_widths_allocate_nothing_and_say_what() {
        let mut b = encode(&Meta { tails: vec![], note: String::new(), ..meta() });
        // The tails length is the second-last byte (an empty list, then an empty note).
        let n = b.len();
        b[n - 2] = 253;
        b.truncate(n - 1);
        b.extend((1u64 << 60).to_le_bytes());
        b.push(0);
        let e = decode(&b).unwrap_err();
        assert!(e.starts_with("tails: 1152921504606846976 items claimed"), "{e}");
        let mut b = encode(&Meta { format: 3, ..meta() });
        b[0] = 254;
        assert!(decode(&b).unwrap_err().starts_with("format: integer tag 254"));
        let mut wide = vec![253];
        wide.extend(u64::MAX.to_le_bytes());
        assert!(decode(&wide).unwrap_err().contains("does not fit 32 bits"));
    }
}
