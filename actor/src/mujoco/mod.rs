//! The MuJoCo environments, stepped with mujoco-rs 7 on the MuJoCo 3.17.0
//! library of the project venv (the same `libmujoco.so` the Python
//! references use, so the same calls give the same numbers):
//!
//! - [`pen`]: gymnasium-robotics' `AdroitHandPen-v1` (`pen`) and its
//!   touch-only variant (`pen-touch`), with swappable objects.
//! - [`screwdriver`]: the paper's pick-screwdriver robot task on the
//!   Adroit hand and arm of gymnasium-robotics' relocate model
//!   (`pick-screwdriver-touch`), with Table I's objects.
//! - [`pull_tab`]: the paper's hook-pull-tab robot task, one finger and a
//!   can on this project's own model (`hook-pull-tab-touch`).
//! - [`fingertip`]: the fingertip force and contact point both read, as a
//!   fingertip force-torque sensor gives them.
//! - [`quadruped`]: dm_control's quadruped walk from state
//!   (`quadruped-walk`) and from flickering 64x64 pixels
//!   (`quadruped-walk-pixels`), rendered headless by [`render`].
//!
//! Assets are read from the packages in the venv (gymnasium-robotics,
//! dm-control), never copied into this repository; each env has an
//! environment variable to point elsewhere. Compiled models are cached per
//! process and copied per env (an env edits its own copy: the pen's goal
//! orientation lives in the model).

pub mod fingertip;
pub mod pen;
pub mod pull_tab;
pub mod quadruped;
pub mod render;
pub mod screwdriver;
pub mod xml;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use mujoco_rs::prelude::{MjData, MjModel, MjtDisableBit, MjtObjBase};
use mujoco_rs::wrappers::MjVfs;

use crate::env::EnvError;

/// A simulation owning its model (the envs edit theirs).
pub type Sim = MjData<Box<MjModel>>;

/// The version of the MuJoCo library this process runs (e.g. `3.17.0`).
pub fn version() -> &'static str {
    mujoco_rs::mujoco_version()
}

/// The venv's `site-packages` directory (`lib/python3.X/site-packages`
/// under [`crate::python::venv_dir`]); the `python3.11` path when none
/// exists, so that error messages still name a concrete place.
pub fn site_packages() -> PathBuf {
    let lib = crate::python::venv_dir().join("lib");
    let found = std::fs::read_dir(&lib).ok().and_then(|entries| {
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
            .map(|e| e.path().join("site-packages"))
            .filter(|p| p.is_dir())
            .collect();
        dirs.sort();
        dirs.pop()
    });
    found.unwrap_or_else(|| lib.join("python3.11").join("site-packages"))
}

/// `$var` if set, else `default`.
pub(crate) fn dir_from_env(var: &str, default: impl FnOnce() -> PathBuf) -> PathBuf {
    std::env::var_os(var).map(PathBuf::from).unwrap_or_else(default)
}

/// The error for a model file that is not there.
pub(crate) fn missing_asset(task: &str, path: &Path, var: &str) -> EnvError {
    EnvError::Unavailable {
        task: task.into(),
        message: format!(
            "MuJoCo model file {} does not exist; run scripts/setup.sh to install the asset packages into the \
             project venv, or set {var} to the directory that holds it",
            path.display()
        ),
    }
}

/// A model source: the file and, where the env edits it, the edited text
/// (loaded through a virtual file named like the file, so relative includes
/// and mesh directories still resolve next to it).
pub(crate) struct ModelSource<'a> {
    pub path: &'a Path,
    pub text: Option<String>,
}

static CACHE: Mutex<Vec<(String, Arc<MjModel>)>> = Mutex::new(Vec::new());

/// The compiled model for `key`, compiled by `build` the first time in this
/// process, returned as a copy the caller owns.
pub(crate) fn cached_model(key: &str, build: impl FnOnce() -> Result<MjModel, EnvError>) -> Result<Box<MjModel>, EnvError> {
    if let Some((_, m)) = CACHE.lock().unwrap_or_else(|e| e.into_inner()).iter().find(|(k, _)| k == key) {
        return Ok(Box::new(MjModel::clone(m)));
    }
    let model = Arc::new(build()?);
    let copy = Box::new(MjModel::clone(&model));
    CACHE.lock().unwrap_or_else(|e| e.into_inner()).push((key.to_string(), model));
    Ok(copy)
}

/// Compiles a model; MuJoCo's own message on failure.
pub(crate) fn compile(task: &str, source: ModelSource<'_>) -> Result<MjModel, EnvError> {
    let backend = |message: String| EnvError::Backend { task: task.into(), message };
    let result = match source.text {
        None => MjModel::from_xml(source.path),
        Some(text) => {
            let mut vfs = MjVfs::new();
            vfs.add_from_buffer(source.path, text.as_bytes())
                .map_err(|e| backend(format!("cannot stage the edited {}: {e}", source.path.display())))?;
            MjModel::from_xml_vfs(source.path, &vfs)
        }
    };
    result.map_err(|e| backend(format!("MuJoCo could not load {}: {e}", source.path.display())))
}

/// A compiled model's id of a named element, or an error naming it.
pub(crate) fn id_of(task: &str, model: &MjModel, kind: MjtObjBase, name: &str) -> Result<usize, EnvError> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| EnvError::Backend { task: task.into(), message: format!("the model has no {kind:?} named '{name}'") })
}

/// `mj_forward` with actuation disabled: what dm_control's
/// `Physics.after_reset` runs ("we don't yet have meaningful control
/// inputs"); it gives the acceleration-stage sensors of the first
/// observation.
pub(crate) fn forward_without_actuation(sim: &mut Sim) {
    let flags = sim.model_opt().disableflags;
    sim.model_opt_mut().disableflags = flags | MjtDisableBit::mjDSBL_ACTUATION as i32;
    sim.forward();
    sim.model_opt_mut().disableflags = flags;
}

/// MuJoCo's counts of non-finite or huge positions, velocities or
/// accelerations (`mjWARN_BADQPOS`, `_BADQVEL`, `_BADQACC`). On one, MuJoCo
/// resets the state to the model's defaults (which also clears these
/// counts, then counts the warning) and goes on.
fn divergences(sim: &Sim) -> i32 {
    use mujoco_rs::wrappers::mj_data::MjtWarning;
    let w = sim.warning();
    [MjtWarning::mjWARN_BADQPOS, MjtWarning::mjWARN_BADQVEL, MjtWarning::mjWARN_BADQACC].iter().map(|&k| w[k as usize].number).sum()
}

/// The Adroit tasks' action map (gymnasium-robotics v1's): an action in
/// `[-1, 1]` per actuator sets `ctrl = mean + a * half_range` of its
/// `ctrlrange`.
#[derive(Debug, Clone)]
pub(crate) struct ActuatorMap {
    mean: Vec<f64>,
    half_range: Vec<f64>,
}

impl ActuatorMap {
    pub(crate) fn new(model: &MjModel) -> Self {
        let r = model.actuator_ctrlrange();
        // np.mean(ctrlrange, axis=1) and 0.5 * (high - low), as v1 writes them.
        ActuatorMap { mean: r.iter().map(|r| (r[0] + r[1]) / 2.0).collect(), half_range: r.iter().map(|r| 0.5 * (r[1] - r[0])).collect() }
    }

    pub(crate) fn control(&self, i: usize, a: f32) -> f64 {
        self.mean[i] + a as f64 * self.half_range[i]
    }

    /// Writes the controls of the (clipped) action `a` into `sim`.
    pub(crate) fn apply(&self, sim: &mut Sim, a: &[f32]) {
        for (i, c) in sim.ctrl_mut().iter_mut().enumerate() {
            *c = self.control(i, a[i]);
        }
    }
}

/// `n` physics steps; whether MuJoCo found the state diverged meanwhile and
/// reset it (see [`divergences`]): then a step is not a transition of the
/// task. A reset shows as a warning count that changed, or as the
/// simulation clock going back (a second divergence after a first, with no
/// reset of the env between, leaves the count at 1).
pub(crate) fn step_physics(sim: &mut Sim, n: usize) -> bool {
    let before = divergences(sim);
    let mut diverged = false;
    for _ in 0..n {
        let t = sim.time();
        sim.step();
        diverged |= sim.time() < t;
    }
    diverged || divergences(sim) != before
}

/// An f64 slice as f32 values appended to `out`.
pub(crate) fn push_f32(out: &mut Vec<f32>, values: &[f64]) {
    out.extend(values.iter().map(|&v| v as f32));
}
