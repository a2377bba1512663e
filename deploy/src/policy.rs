//! The learner's acting network behind the actor's `Policy` trait, and the
//! acting-snapshot file (`checkpoints/acting.bin`) that `tcl eval` loads.
//!
//! acting.bin (little endian): magic "TCLACT01", layout hash u64, version
//! u64, updates u64, length u64, the f32 parameters, CRC-32 of all before.

use actor::acting::Policy;
use anyhow::{bail, Context, Result};
use learner::{ActState, ActingNet};
use proto::Config;
use std::path::Path;
use tch::{Device, Tensor};

/// [`ActingNet`] on CPU with the recurrent state of E envs.
pub struct TorchPolicy {
    net: ActingNet,
    state: ActState,
    first: Vec<bool>,
    obs_dim: i64,
    act_dim: i64,
}

impl TorchPolicy {
    pub fn new(cfg: &Config, spec: &proto::spec::EnvSpec, envs: usize) -> Result<TorchPolicy> {
        let net = ActingNet::new(&cfg.learner, spec, Device::Cpu)?;
        let state = net.initial_state(envs as i64);
        Ok(TorchPolicy { net, state, first: vec![true; envs], obs_dim: spec.obs_dim() as i64, act_dim: spec.action_dim as i64 })
    }
}

impl Policy for TorchPolicy {
    fn param_len(&self) -> usize {
        self.net.num_floats()
    }
    fn layout_hash(&self) -> u64 {
        self.net.layout_hash()
    }
    fn load_flat(&mut self, params: &[f32]) {
        // The transport checked layout and length; the learner refuses
        // non-finite snapshots at publish time.
        self.net.load_flat(params).expect("snapshot checked by the transport");
    }
    fn reset(&mut self, e: usize) {
        self.first[e] = true;
    }
    fn act(&mut self, obs: &[f32], prev_action: &[f32], out: &mut [f32]) {
        let e = self.first.len() as i64;
        let o = Tensor::from_slice(obs).view([e, self.obs_dim]);
        let p = Tensor::from_slice(prev_action).view([e, self.act_dim]);
        let (a, s) = self.net.act_step(&o, &p, &self.first, &self.state).expect("shapes fixed at construction");
        self.state = s;
        self.first.fill(false);
        a.contiguous().view([-1]).copy_data(out, out.len());
    }
    fn memory(&self) -> Option<Vec<f32>> {
        let h = self.net.memory(&self.state)?.get(0).contiguous();
        Vec::<f32>::try_from(h).ok()
    }
}

const MAGIC: &[u8; 8] = b"TCLACT01";

/// Writes an acting snapshot atomically.
pub fn save_acting(path: &Path, layout_hash: u64, version: u64, updates: u64, params: &[f32]) -> Result<()> {
    let mut b = Vec::with_capacity(40 + 4 * params.len() + 4);
    b.extend_from_slice(MAGIC);
    for v in [layout_hash, version, updates, params.len() as u64] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    for x in params {
        b.extend_from_slice(&x.to_le_bytes());
    }
    let crc = crc32(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, &b).with_context(|| format!("write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("write {}", path.display()))?;
    Ok(())
}

/// An acting snapshot read back: (layout hash, version, updates, params).
pub fn load_acting(path: &Path) -> Result<(u64, u64, u64, Vec<f32>)> {
    let b = std::fs::read(path).with_context(|| format!("read {}", path.display()))?;
    if b.len() < 44 || &b[..8] != MAGIC {
        bail!("{} is not an acting snapshot", path.display());
    }
    let (body, tail) = b.split_at(b.len() - 4);
    if crc32(body) != u32::from_le_bytes(tail.try_into().unwrap()) {
        bail!("{} is corrupt (CRC mismatch)", path.display());
    }
    let word = |i: usize| u64::from_le_bytes(body[8 + 8 * i..16 + 8 * i].try_into().unwrap());
    let (hash, version, updates, len) = (word(0), word(1), word(2), word(3) as usize);
    if body.len() != 40 + 4 * len {
        bail!("{} is truncated", path.display());
    }
    let params = body[40..].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    Ok((hash, version, updates, params))
}

fn crc32(b: &[u8]) -> u32 {
    crc32fast::hash(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xcbf4_3926);
    }

    #[test]
    fn acting_snapshot_round_trips_and_detects_corruption() {
        let p = std::env::temp_dir().join(format!("tcl-acting-{}.bin", std::process::id()));
        save_acting(&p, 7, 3, 300, &[1.0, -2.5, 3.25]).unwrap();
        assert_eq!(load_acting(&p).unwrap(), (7, 3, 300, vec![1.0, -2.5, 3.25]));
        let mut b = std::fs::read(&p).unwrap();
        b[45] ^= 1;
        std::fs::write(&p, &b).unwrap();
        assert!(load_acting(&p).unwrap_err().to_string().contains("corrupt"));
    }
}
