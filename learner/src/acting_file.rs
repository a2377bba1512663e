//! The acting-snapshot files: the published acting networks with their
//! version, written by the learner beside its checkpoint.
//!
//! - `acting.bin`, loaded by `tcl eval` and `tcl probe` (little endian):
//!   magic "TCLACT01", layout hash u64, version u64, updates u64, length
//!   u64, the f32 parameters, CRC-32 of all before.
//! - `acting.safetensors`, for Python (`actor/py/load_policy.py`): the same
//!   parameters as named f32 tensors (the acting network's layout: `f.*`,
//!   `h.lstm.*`, `h.head.*` for td3-tcl, `a_f.*`, `a_rnn.*` for td3-lstm, `pi.*` for
//!   all; linear weights `[in, out]`, LSTM gates `[i, f, o, g]`) and a
//!   `__metadata__` block ([`acting_metadata`]: task, algorithm, sizes,
//!   action bounds, observation normalisation).

use crate::error::{LearnerError, Result};
use std::collections::BTreeMap;
use std::path::Path;

const MAGIC: &[u8; 8] = b"TCLACT01";

/// An acting snapshot as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct ActingFile {
    pub layout_hash: u64,
    pub version: u64,
    pub updates: u64,
    pub params: Vec<f32>,
}

/// Writes an acting snapshot durably ([`proto::durable`]).
pub fn save(path: &Path, layout_hash: u64, version: u64, updates: u64, params: &[f32]) -> Result<()> {
    let mut b = Vec::with_capacity(40 + 4 * params.len() + 4);
    b.extend_from_slice(MAGIC);
    for v in [layout_hash, version, updates, params.len() as u64] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    for x in params {
        b.extend_from_slice(&x.to_le_bytes());
    }
    let crc = crc32fast::hash(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    proto::durable::write_atomic(path, &b).map_err(|source| LearnerError::Io { path: path.to_owned(), source })
}

/// Reads an acting snapshot back; a wrong magic, length or CRC is an error naming the file.
pub fn load(path: &Path) -> Result<ActingFile> {
    let b = std::fs::read(path).map_err(|source| LearnerError::Io { path: path.to_owned(), source })?;
    if b.len() < 44 || &b[..8] != MAGIC {
        return Err(LearnerError::checkpoint(path, "not an acting snapshot"));
    }
    let (body, tail) = b.split_at(b.len() - 4);
    if crc32fast::hash(body) != u32::from_le_bytes(tail.try_into().expect("4 bytes")) {
        return Err(LearnerError::checkpoint(path, "corrupt (CRC mismatch)"));
    }
    let word = |i: usize| u64::from_le_bytes(body[8 + 8 * i..16 + 8 * i].try_into().expect("8 bytes"));
    let (layout_hash, version, updates, len) = (word(0), word(1), word(2), word(3) as usize);
    if body.len() != 40 + 4 * len {
        return Err(LearnerError::checkpoint(path, "truncated"));
    }
    let params = body[40..].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
    Ok(ActingFile { layout_hash, version, updates, params })
}

/// Format tag of `acting.safetensors`' metadata.
pub const SAFETENSORS_FORMAT: &str = "tcl-acting-v1";

/// What a loader needs besides the tensors to rebuild and run the policy.
pub fn acting_metadata(cfg: &proto::config::Learner, spec: &proto::spec::EnvSpec, version: u64, updates: u64, layout_hash: u64) -> BTreeMap<String, String> {
    let list = |v: &[f32]| serde_json::to_string(v).expect("floats as JSON");
    let image = crate::conv::is_image_spec(spec);
    [
        ("format", SAFETENSORS_FORMAT.to_string()),
        ("task", spec.name.clone()),
        ("algo", cfg.algo.to_string()),
        ("obs_dim", spec.obs_dim().to_string()),
        ("act_dim", spec.action_dim.to_string()),
        ("hidden", cfg.hidden.to_string()),
        ("z_dim", cfg.z_dim.to_string()),
        ("lstm_hidden", cfg.lstm_hidden.to_string()),
        ("d_q", cfg.d_q.to_string()),
        ("frame_stack", crate::nets::FRAME_STACK.to_string()),
        ("image", image.to_string()),
        ("action_low", list(&spec.action_low)),
        ("action_high", list(&spec.action_high)),
        // Offline algorithms normalise by the dataset's statistics
        // (the tensors obs_norm.mean / obs_norm.std); the others act on raw
        // observations.
        ("obs_normalisation", if cfg.algo.behaviour_cloning() { "dataset" } else { "none" }.to_string()),
        // With learner.memory_deltas the memory LSTM also reads
        // clip((o_t - o_{t-1}) / delta_norm.scale, +-10) (zero at an episode's first step).
        ("memory_deltas", cfg.memory_deltas.to_string()),
        ("version", version.to_string()),
        ("updates", updates.to_string()),
        ("layout_hash", format!("{layout_hash:#018x}")),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// Writes named f32 tensors (`layout` over the flat `params`, in order) and
/// `metadata` as a safetensors file, atomically.
pub fn save_safetensors(path: &Path, layout: &[(String, Vec<i64>)], params: &[f32], metadata: &BTreeMap<String, String>) -> Result<()> {
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), serde_json::to_value(metadata).expect("strings as JSON"));
    let mut offset = 0usize;
    for (name, shape) in layout {
        let n: usize = shape.iter().product::<i64>() as usize;
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [4 * offset, 4 * (offset + n)]}),
        );
        offset += n;
    }
    if offset != params.len() {
        return Err(LearnerError::checkpoint(path, format!("layout holds {offset} floats, the snapshot {}", params.len())));
    }
    let mut text = serde_json::to_string(&header).expect("header as JSON").into_bytes();
    while !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    let mut b = Vec::with_capacity(8 + text.len() + 4 * params.len());
    b.extend_from_slice(&(text.len() as u64).to_le_bytes());
    b.extend_from_slice(&text);
    for x in params {
        b.extend_from_slice(&x.to_le_bytes());
    }
    proto::durable::write_atomic(path, &b).map_err(|source| LearnerError::Io { path: path.to_owned(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32fast::hash(b"123456789"), 0xcbf4_3926);
    }

    #[test]
    fn acting_snapshot_round_trips_and_detects_corruption() {
        let p = std::env::temp_dir().join(format!("tcl-acting-{}.bin", std::process::id()));
        save(&p, 7, 3, 300, &[1.0, -2.5, 3.25]).unwrap();
        assert_eq!(load(&p).unwrap(), ActingFile { layout_hash: 7, version: 3, updates: 300, params: vec![1.0, -2.5, 3.25] });
        let mut b = std::fs::read(&p).unwrap();
        b[45] ^= 1;
        std::fs::write(&p, &b).unwrap();
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("corrupt") && e.contains("tcl-acting-"), "{e}");
        std::fs::write(&p, b"short").unwrap();
        assert!(load(&p).unwrap_err().to_string().contains("not an acting snapshot"));
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn safetensors_round_trip_through_tch_with_names_and_shapes() {
        let p = std::env::temp_dir().join(format!("tcl-acting-{}.safetensors", std::process::id()));
        let layout = vec![("a.w".to_string(), vec![2, 3]), ("a.b".to_string(), vec![3])];
        let params: Vec<f32> = (0..9).map(|i| i as f32 * 0.5).collect();
        let meta: BTreeMap<String, String> = [("task".to_string(), "t".to_string())].into();
        save_safetensors(&p, &layout, &params, &meta).unwrap();
        let back: std::collections::HashMap<String, tch::Tensor> = tch::Tensor::read_safetensors(&p).unwrap().into_iter().collect();
        assert_eq!(back["a.w"].size(), [2, 3]);
        assert_eq!(Vec::<f32>::try_from(back["a.b"].shallow_clone()).unwrap(), [3.0, 3.5, 4.0]);
        assert!(save_safetensors(&p, &layout, &params[..8], &meta).is_err());
        std::fs::remove_file(&p).unwrap();
    }
}
