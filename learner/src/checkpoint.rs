//! Checkpoint and resume: everything a learner needs to continue
//! bit-exactly — online and target networks, Adam moments and step counts,
//! the update counter and the seed of the noise stream (the target noise of
//! update u is drawn from torch seeded with a function of (seed, u), so the
//! counter is the RNG state).
//!
//! A checkpoint directory holds generations. Generation g is a tensors file
//! `learner-g<g>.safetensors` (tensors named `online/<group>/<param>`,
//! `target/..`, `adam_m/..`, `adam_v/..`) and a manifest that names it with
//! its CRC-32. `learner.toml` is the newest manifest, `learner.prev.toml`
//! the one before. A save writes and fsyncs the new tensors file under its
//! own name, then copies the current manifest to `learner.prev.toml` (only
//! if its tensors match their CRC: a damaged newest generation never
//! displaces a whole fallback), then replaces `learner.toml` (each step a durable atomic replacement,
//! [`proto::durable`]), then deletes tensors files neither manifest names.
//! A kill at any point leaves at least one complete generation. A load
//! takes the newest generation whose tensors match its manifest's CRC and
//! falls back to the previous one, saying why; one that belongs to another
//! network is refused, never skipped. Format-1 checkpoints (one
//! `learner.safetensors`, no CRC) still load.

use crate::error::{LearnerError, Result};
use crate::learner::Learner;
use crate::params::layout_hash;
use proto::config::Learner as LearnerConfig;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// File names inside a checkpoint directory.
/// The tensors file of format-1 checkpoints.
pub const TENSORS_FILE: &str = "learner.safetensors";
/// The newest generation's manifest.
pub const MANIFEST_FILE: &str = "learner.toml";
/// The previous generation's manifest (the fallback).
pub const PREVIOUS_MANIFEST_FILE: &str = "learner.prev.toml";
const FORMAT: u32 = 2;
/// Formats this build reads.
const READS: [u32; 2] = [1, 2];

/// The tensors file of generation `g`.
fn tensors_file(g: u64) -> String {
    format!("learner-g{g:08}.safetensors")
}

/// What a load restored.
#[derive(Debug, Clone, PartialEq)]
pub struct Restored {
    /// The manifest it came from.
    pub manifest: std::path::PathBuf,
    pub updates: u64,
    /// Why the newest generation was passed over, when it was.
    pub skipped: Option<String>,
}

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
    /// CRC-32 of the tensors file, hex (empty in format 1).
    #[serde(default)]
    pub tensors_crc32: String,
    /// Generation number (0 in format 1).
    #[serde(default)]
    pub generation: u64,
    pub groups: Vec<GroupManifest>,
    /// The learner config the checkpoint was trained with.
    pub learner: LearnerConfig,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LearnerError + '_ {
    move |source| LearnerError::Io { path: path.to_owned(), source }
}

impl Learner {
    /// Writes a new checkpoint generation into `dir` (created if missing);
    /// see the module docs for the order that keeps one complete.
    pub fn save_checkpoint(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let newest = dir.join(MANIFEST_FILE);
        let prev = dir.join(PREVIOUS_MANIFEST_FILE);
        let (current, previous) = (Self::read_manifest_file(&newest).ok(), Self::read_manifest_file(&prev).ok());
        let generation = current.iter().chain(&previous).map(|m| m.generation).max().unwrap_or(0) + 1;
        let named: Vec<(String, Tensor)> =
            self.state_tensors().into_iter().map(|(n, t)| (n, t.to_device(Device::Cpu).contiguous())).collect();
        let tensors = tensors_file(generation);
        let tpath = dir.join(&tensors);
        let tmp = proto::durable::temp_path(&tpath);
        if let Err(e) = Tensor::write_safetensors(&named, &tmp) {
            let _ = std::fs::remove_file(&tmp);
            return Err(e.into());
        }
        proto::durable::commit(&tmp, &tpath).map_err(io(&tpath))?;
        let crc = crc32fast::hash(&std::fs::read(&tpath).map_err(io(&tpath))?);
        let manifest = Manifest { tensors: tensors.clone(), tensors_crc32: format!("{crc:08x}"), generation, ..self.manifest() };
        let text = toml::to_string(&manifest).map_err(|e| LearnerError::checkpoint(dir, format!("manifest: {e}")))?;
        // The fallback becomes the newest generation only if that one is
        // whole (its tensors match their CRC); a damaged newest one leaves
        // the older fallback in place.
        let fallback = match current.filter(|m| Self::tensors_intact(dir, m)) {
            Some(m) => {
                let bytes = std::fs::read(&newest).map_err(io(&newest))?;
                proto::durable::write_atomic(&prev, &bytes).map_err(io(&prev))?;
                Some(m)
            }
            None => previous,
        };
        proto::durable::write_atomic(&newest, text.as_bytes()).map_err(io(&newest))?;
        let keep: Vec<String> = std::iter::once(tensors).chain(fallback.map(|m| m.tensors)).collect();
        Self::remove_tensors_except(dir, &keep);
        Ok(())
    }

    /// Whether the tensors file `m` names exists and matches its CRC (a
    /// format-1 manifest has none: the file must exist).
    fn tensors_intact(dir: &Path, m: &Manifest) -> bool {
        match std::fs::read(dir.join(&m.tensors)) {
            Ok(bytes) => m.tensors_crc32.is_empty() || format!("{:08x}", crc32fast::hash(&bytes)) == m.tensors_crc32,
            Err(_) => false,
        }
    }

    /// Deletes the tensors files of `dir` other than `keep` (best effort: a
    /// leftover file wastes space, it is never read).
    fn remove_tensors_except(dir: &Path, keep: &[String]) {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let ours = name == TENSORS_FILE || (name.starts_with("learner-g") && name.ends_with(".safetensors"));
            if ours && !keep.contains(&name) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }

    /// Whether `dir` holds a checkpoint to resume from (either manifest).
    pub fn has_checkpoint(dir: &Path) -> bool {
        dir.join(MANIFEST_FILE).exists() || dir.join(PREVIOUS_MANIFEST_FILE).exists()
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
            tensors_crc32: String::new(),
            generation: 0,
            groups,
            learner: self.cfg.clone(),
        }
    }

    /// Reads the newest manifest of the checkpoint in `dir`.
    pub fn read_manifest(dir: &Path) -> Result<Manifest> {
        Self::read_manifest_file(&dir.join(MANIFEST_FILE))
    }

    /// Reads one manifest file (`learner.toml` or `learner.prev.toml`).
    pub fn read_manifest_file(path: &Path) -> Result<Manifest> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let m: Manifest = toml::from_str(&text)
            .map_err(|e| LearnerError::checkpoint(path, format!("manifest does not parse: {e}")))?;
        if !READS.contains(&m.format) {
            return Err(LearnerError::checkpoint(path, format!("format {} (this build reads {READS:?})", m.format)));
        }
        Ok(m)
    }

    /// Restores this learner from the newest usable generation of the
    /// checkpoint in `dir`. The learner must have been built for the same
    /// algorithm, env dims and network sizes; otherwise nothing is changed
    /// and the error says what differs.
    pub fn load_checkpoint(&mut self, dir: &Path) -> Result<Restored> {
        let newest = dir.join(MANIFEST_FILE);
        let why = match self.load_generation(&newest) {
            Ok(()) => {
                self.restored_delta_scale();
                return Ok(Restored { manifest: newest, updates: self.updates, skipped: None });
            }
            Err(Load::Refused(e)) => return Err(e),
            Err(Load::Damaged(e)) => e,
        };
        let prev = dir.join(PREVIOUS_MANIFEST_FILE);
        if !prev.exists() {
            return Err(why);
        }
        match self.load_generation(&prev) {
            Ok(()) => {
                self.restored_delta_scale();
                Ok(Restored { manifest: prev, updates: self.updates, skipped: Some(why.to_string()) })
            }
            Err(Load::Refused(e) | Load::Damaged(e)) => Err(LearnerError::checkpoint(
                dir,
                format!("no usable generation: the newest: {why}; the previous: {e}"),
            )),
        }
    }

    /// After a restore: the scale of d_t is set unless it is still the ones
    /// it starts with (a checkpoint written before the first batch that could
    /// fit it); then the next such batch fits it.
    fn restored_delta_scale(&mut self) {
        self.delta_fitted = self.delta_scale().is_some_and(|s| s.iter().any(|v| *v != 1.0));
    }

    /// Loads the generation of the manifest `mpath`.
    fn load_generation(&mut self, mpath: &Path) -> std::result::Result<(), Load> {
        let m = Self::read_manifest_file(mpath).map_err(Load::Damaged)?;
        let dir = mpath.parent().unwrap_or(Path::new("."));
        let mpath = mpath.to_owned();
        let refused = |e| Load::Refused(e);
        let mine = self.manifest();
        let differ = |what: &str, theirs: String, ours: String| {
            refused(LearnerError::checkpoint(&mpath, format!("{what} is {theirs} but this learner has {ours}")))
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
        let damaged = |path: &Path, why: String| Load::Damaged(LearnerError::checkpoint(path, why));
        let seed = u64::from_str_radix(&m.seed, 16).map_err(|e| damaged(&mpath, format!("seed {:?}: {e}", m.seed)))?;
        if m.tensors.contains('/') || m.tensors.contains("..") {
            return Err(damaged(&mpath, format!("tensors {:?} is not a file name in the checkpoint directory", m.tensors)));
        }
        let tpath = dir.join(&m.tensors);
        if !m.tensors_crc32.is_empty() {
            let bytes = std::fs::read(&tpath).map_err(|e| damaged(&tpath, format!("cannot read: {e}")))?;
            let crc = format!("{:08x}", crc32fast::hash(&bytes));
            if crc != m.tensors_crc32 {
                return Err(damaged(&tpath, format!("CRC-32 {crc}, its manifest {} says {}", mpath.display(), m.tensors_crc32)));
            }
        }
        let stored: HashMap<String, Tensor> = Tensor::read_safetensors(&tpath)
            .map_err(|e| damaged(&tpath, format!("cannot read tensors: {e}")))?
            .into_iter()
            .collect();
        // Check everything before touching any state.
        let wanted = self.state_tensors();
        for (name, t) in &wanted {
            let Some(s) = stored.get(name) else {
                return Err(damaged(&tpath, format!("tensor `{name}` is missing")));
            };
            if s.size() != t.size() || s.kind() != Kind::Float {
                return Err(damaged(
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
                return Err(damaged(&tpath, format!("tensor `{name}` holds NaN or Inf")));
            }
        }
        if stored.len() != wanted.len() {
            return Err(damaged(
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

/// Why a generation did not load: it is damaged (try the previous one) or
/// belongs to another network (refuse).
enum Load {
    Damaged(LearnerError),
    Refused(LearnerError),
}
