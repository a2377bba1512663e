//! Entry points of the fuzz targets for the replay's file decoders (see
//! `proto::fuzz`): arbitrary bytes as a checkpoint (or `tclr` dataset) and
//! as an insert log.

use crate::store::{Dims, SequenceStore};
use std::path::Path;

/// The bytes as a checkpoint file, loaded as `tcl replay info` does (no
/// capacity given) and as a replay does (its capacity); then again with
/// the CRC fixed up, so the decoder behind the checksum is reached too.
pub fn checkpoint(data: &[u8]) {
    let p = Path::new("fuzz.ckpt");
    let mut fixed = data.to_vec();
    if let Some(body) = data.len().checked_sub(4) {
        let crc = crc32fast::hash(&data[..body]);
        fixed[body..].copy_from_slice(&crc.to_le_bytes());
    }
    for bytes in [data, &fixed[..]] {
        if let Ok(r) = crate::checkpoint::decode(bytes, p, None, None) {
            let _ = r.store.episodes();
        }
        let _ = crate::checkpoint::decode(bytes, p, Some(Dims { obs: 3, act: 1 }), Some(1024));
    }
}

/// The bytes with every record's CRC recomputed (as far as the lengths
/// frame records), so the record decoder is reached.
fn fix_log_crcs(data: &[u8]) -> Vec<u8> {
    let mut b = data.to_vec();
    let mut at = 0usize;
    while at + 8 <= b.len() {
        let len = u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e <= b.len()) else { break };
        let crc = crc32fast::hash(&b[at + 8..end]);
        b[at + 4..at + 8].copy_from_slice(&crc.to_le_bytes());
        at = end;
    }
    b
}

/// The bytes as an insert log (as given, and with its CRCs fixed up),
/// recovered into an empty store and again into the recovered one.
pub fn wal(data: &[u8]) {
    wal_once(data);
    wal_once(&fix_log_crcs(data));
}

fn wal_once(data: &[u8]) {
    let dir = std::env::temp_dir().join(format!("tcl-fuzz-wal-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        return;
    }
    let log = dir.join("r.wal");
    if std::fs::write(&log, data).is_err() {
        return;
    }
    let mut store = SequenceStore::new(64, Dims { obs: 3, act: 1 });
    let _ = crate::wal::recover(&log, &mut store, 4, || {});
    let _ = crate::wal::recover(&log, &mut store, 4, || {});
}
