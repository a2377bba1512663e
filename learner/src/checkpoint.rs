//! Checkpoint and resume: everything a learner needs to continue
//! bit-exactly — online and target networks, Adam moments and step counts,
//! the update counter and the seed of the noise stream (the target noise of
//! update u is drawn from torch seeded with a function of (seed, u), so the
//! counter is the RNG state).
//!
//! A checkpoint is a directory with `learner.safetensors` (tensors named
//! `online/<group>/<param>`, `target/..`, `adam_m/..`, `adam_v/..`) and
//! `learner.toml` (the manifest). Both are written to temporary names and
//! renamed, the manifest last, so a directory with a manifest holds a
//! complete checkpoint.

use crate::error::{LearnerError, Result};
use crate::learner::Learner;
use crate::params::layout_hash;
use proto::config::Learner as LearnerConfig;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// File names inside a checkpoint directory.
pub const TENSORS_FILE: &str = "learner.safetensors";
pub const MANIFEST_FILE: &str = "learner.toml";
const FORMAT: u32 = 1;

/// One group's entry in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupManifest {
    pub name: String,
    pub numel: i64,
    /// `proto::wire::layout_hash` of the group's layout, hex.
    pub layout_hash: String,
    /// Adam steps taken.
    pub adam_step: u64,
}

/// The manifest of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: u32,
    pub algo: String,
    pub obs_dim: i64,
    pub act_dim: i64,
    /// Updates done.
    pub updates: u64,
    /// Seed of the noise stream, hex (u64 does not fit a TOML integer).
    pub seed: String,
    pub tensors: String,
    pub groups: Vec<GroupManifest>,
    /// The learner config the checkpoint was trained with.
    pub learner: LearnerConfig,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LearnerError + '_ {
    move |source| LearnerError::Io { path: path.to_owned(), source }
}

impl Learner {
    /// Writes a checkpoint into `dir` (created if missing).
    pub fn save_checkpoint(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let named: Vec<(String, Tensor)> =
            self.state_tensors().into_iter().map(|(n, t)| (n, t.to_device(Device::Cpu).contiguous())).collect();
        let tmp = dir.join(format!("{TENSORS_FILE}.tmp"));
        Tensor::write_safetensors(&named, &tmp)?;
        std::fs::rename(&tmp, dir.join(TENSORS_FILE)).map_err(io(dir))?;
        let manifest = self.manifest();
        let text = toml::to_string(&manifest).map_err(|e| LearnerError::checkpoint(dir, format!("manifest: {e}")))?;
        let tmp = dir.join(format!("{MANIFEST_FILE}.tmp"));
        std::fs::write(&tmp, text).map_err(io(&tmp))?;
        std::fs::rename(&tmp, dir.join(MANIFEST_FILE)).map_err(io(dir))?;
        Ok(())
    }

    fn manifest(&self) -> Manifest {
        let opts = [self.opt.encoder.as_ref(), Some(&self.opt.critic), Some(&self.opt.actor)];
        let groups =
            [self.online_groups.encoder.as_ref(), Some(&self.online_groups.critic), Some(&self.online_groups.actor)]
                .into_iter()
                .zip(opts)
                .filter_map(|(g, o)| Some((g?, o?)))
                .map(|(g, o)| GroupManifest {
                    name: g.name().to_string(),
                    numel: g.numel(),
                    layout_hash: format!("{:016x}", layout_hash(&g.layout())),
                    adam_step: o.step,
                })
                .collect();
        Manifest {
            format: FORMAT,
            algo: self.algo.name().to_string(),
            obs_dim: self.dims.obs,
            act_dim: self.dims.act,
            updates: self.updates,
            seed: format!("{:016x}", self.seed),
            tensors: TENSORS_FILE.to_string(),
            groups,
            learner: self.cfg.clone(),
        }
    }

    /// Reads a checkpoint's manifest.
    pub fn read_manifest(dir: &Path) -> Result<Manifest> {
        let path = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).map_err(io(&path))?;
        let m: Manifest = toml::from_str(&text)
            .map_err(|e| LearnerError::checkpoint(&path, format!("manifest does not parse: {e}")))?;
        if m.format != FORMAT {
            return Err(LearnerError::checkpoint(&path, format!("format {} (this build reads {FORMAT})", m.format)));
        }
        Ok(m)
    }

    /// Restores this learner from the checkpoint in `dir`. The learner must
    /// have been built for the same algorithm, env dims and network sizes;
    /// otherwise nothing is changed and the error says what differs.
    pub fn load_checkpoint(&mut self, dir: &Path) -> Result<()> {
        let m = Self::read_manifest(dir)?;
        let mpath = dir.join(MANIFEST_FILE);
        let mine = self.manifest();
        let differ = |what: &str, theirs: String, ours: String| {
            LearnerError::checkpoint(&mpath, format!("{what} is {theirs} but this learner has {ours}"))
        };
        if m.algo != mine.algo {
            return Err(differ("algo", m.algo, mine.algo));
        }
        if (m.obs_dim, m.act_dim) != (mine.obs_dim, mine.act_dim) {
            return Err(differ(
                "(obs_dim, act_dim)",
                format!("{:?}", (m.obs_dim, m.act_dim)),
                format!("{:?}", (mine.obs_dim, mine.act_dim)),
            ));
        }
        let names = |g: &[GroupManifest]| {
            g.iter().map(|g| format!("{}:{}", g.name, g.layout_hash)).collect::<Vec<_>>().join(", ")
        };
        if m.groups.len() != mine.groups.len()
            || m.groups.iter().zip(&mine.groups).any(|(a, b)| a.name != b.name || a.layout_hash != b.layout_hash)
        {
            return Err(differ("the network layout (group:hash)", names(&m.groups), names(&mine.groups)));
        }
        let seed = u64::from_str_radix(&m.seed, 16)
            .map_err(|e| LearnerError::checkpoint(&mpath, format!("seed {:?}: {e}", m.seed)))?;
        let tpath = dir.join(&m.tensors);
        let stored: HashMap<String, Tensor> = Tensor::read_safetensors(&tpath)
            .map_err(|e| LearnerError::checkpoint(&tpath, format!("cannot read tensors: {e}")))?
            .into_iter()
            .collect();
        // Check everything before touching any state.
        let wanted = self.state_tensors();
        for (name, t) in &wanted {
            let Some(s) = stored.get(name) else {
                return Err(LearnerError::checkpoint(&tpath, format!("tensor `{name}` is missing")));
            };
            if s.size() != t.size() || s.kind() != Kind::Float {
                return Err(LearnerError::checkpoint(
                    &tpath,
                    format!(
                        "tensor `{name}` has shape {:?} kind {:?}, expected {:?} Float",
                        s.size(),
                        s.kind(),
                        t.size()
                    ),
                ));
            }
            if !bool::try_from(s.isfinite().all()).unwrap_or(false) {
                return Err(LearnerError::checkpoint(&tpath, format!("tensor `{name}` holds NaN or Inf")));
            }
        }
        if stored.len() != wanted.len() {
            return Err(LearnerError::checkpoint(
                &tpath,
                format!("holds {} tensors, expected {}", stored.len(), wanted.len()),
            ));
        }
        tch::no_grad(|| {
            for (name, t) in &wanted {
                t.shallow_clone().copy_(&stored[name]);
            }
        });
        let opts = [self.opt.encoder.as_mut(), Some(&mut self.opt.critic), Some(&mut self.opt.actor)];
        for (o, g) in opts.into_iter().flatten().zip(&m.groups) {
            o.step = g.adam_step;
        }
        if let Some(t) = self.temperature.as_mut() {
            // Stepped with the actor (its Adam is the last group's).
            t.adam.step = self.opt.actor.step;
        }
        self.updates = m.updates;
        self.seed = seed;
        Ok(())
    }
}
