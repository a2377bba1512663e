//! dm_control's quadruped walk (`suite.load("quadruped", "walk")`,
//! dm-control 1.0.50), from state (`quadruped-walk`) and from flickering
//! pixels (`quadruped-walk-pixels`, the paper's "Quadruped Walk from DMC
//! Vision" with each frame blanked with probability 0.5).
//!
//! **Model.** `suite/quadruped.xml` with dm_control's walk edits
//! (`quadruped.make_model(floor_size=10)`): floor size `10 10 .5`, the four
//! walls, the ball and the target removed, the terrain geom removed, every
//! rangefinder sensor removed; `./common/*.xml` resolve next to the file
//! (assets from the venv's dm-control package, or `$TCL_DMC_SUITE`).
//! nq 23, nv 22, nu 12, na 12 (filter actuators).
//!
//! **Dynamics, exactly dm_control's.** Physics timestep 0.005 s from the
//! XML; control timestep 0.02 s, so 4 physics steps per control step, done
//! as dm_control's `legacy_step` does: `mj_step2`, 3 x `mj_step`,
//! `mj_step1`, so that position/velocity quantities (and sensors) match the
//! new state while acceleration sensors (accelerometer, force, torque) come
//! from the last step2, as in dm_control. The action sets `ctrl` (clipped
//! to the actuators' `ctrlrange`, the action bounds; MuJoCo clamps there
//! too). The episode is dm_control's 20 s time limit: 1000 control steps,
//! then truncated (never terminated).
//!
//! **Action repeat** (default 2, [`crate::EnvOptions::action_repeat`]):
//! one env step holds the action for `repeat` control steps and returns the
//! sum of their rewards and the observation after the last; an episode is
//! 1000 / repeat env steps (500). 2 is the DMC Vision convention (DreamerV3's
//! `dmc_vision` and DrQ-v2 use action repeat 2 for every task); the state
//! task uses the same so the two variants are comparable step for step.
//! `action_repeat = 1` gives dm_control's own control step.
//!
//! **Reward** (`Move(desired_speed=0.5)`): `upright * move` with
//! `upright = tolerance(torso_zz, bounds=(1, inf), margin=2, linear,
//! value_at_margin=0) = (1 + zz) / 2` and `move = tolerance(vx, bounds=(0.5,
//! inf), margin=0.5, linear, value_at_margin=0.5)` on the torso's local
//! forward velocity (velocimeter), evaluated after each control step.
//!
//! **Reset**: a random orientation (4 standard normals, normalised, from the
//! seed), raised from z = 0 in 1 cm steps until nothing touches (dm_control's
//! `_find_non_contacting_height`); joints at 0, velocities and activations
//! 0; then `mj_forward` with actuation disabled (dm_control's
//! `after_reset`). [`Env::reset_to`] sets qpos (23), qvel (22) and act (12)
//! instead, with the same resets and forward around it.
//!
//! **Observations.** `quadruped-walk`: dm_control's walk observation
//! flattened in its order (78): `egocentric_state` (44: the 16 hinge angles,
//! their 16 velocities, the 12 actuator activations), `torso_velocity` (3),
//! `torso_upright` (1), `imu` (6: accelerometer then gyro, sensor order),
//! `force_torque` (24: arcsinh of the 4 toe force sensors then the 4 toe
//! torque sensors). `quadruped-walk-pixels`: one 64x64 RGB frame from
//! camera 2 (`y`, a side view tracking the body's centre of mass; the
//! camera DreamerV3's DMC wrapper picks for the quadruped tasks — camera 0,
//! `global`, is far away and `egocentric` sees mostly floor) as 12288 f32
//! in `[0, 1]` in **CHW** order ([`OBS_SHAPE_CHW`]: all red values row by
//! row from the top, then green, then blue), what a CNN takes without a
//! transpose. With probability 0.5 per frame (the reset frame included,
//! drawn from the seed) the frame is blanked: all zeros, and then not
//! rendered at all. The renderer (a thread of its own, see [`render`])
//! starts at the first reset, so reading the spec needs no OpenGL; where
//! none is available that reset fails with [`EnvError::Unavailable`]
//! naming the Debian packages. It uses the visual settings for speed:
//! `shadowsize 0`, `offsamples 0`, offscreen buffer 64x64, floor
//! reflectance 0 (STACK.md: 21 fps stock, ~300 fps so; ~525 frames/s
//! measured here on llvmpipe). With the same edits, dm_control's own
//! `physics.render(64, 64, camera_id=2)` gives the same pixels
//! (`tests/quadruped_pixels.rs`).
//!
//! Info scalars: `upright`, `move`, `forward_velocity` (of the last control
//! step), and for the pixel task `blanked`. Privileged state: `qpos` (23)
//! and `qvel` (22). No heuristic policy.

use std::path::PathBuf;

use mujoco_rs::prelude::{MjModel, MjtIntegrator, MjtJoint, MjtObjBase, MjtSensor};
use proto::spec::{EnvSpec, ObsField};

use super::render::{self, Camera};
use super::{xml, Sim};
use crate::env::{self, clip_action, Env, EnvError, EnvOptions, EpisodeClock, Info, Reset, Step, TaskOption};
use crate::rng::Rng;

/// dm_control's walk speed (m/s): the move reward is 1 at or above it.
pub const WALK_SPEED: f64 = 0.5;
/// dm_control's control timestep (s).
pub const CONTROL_TIMESTEP: f64 = 0.02;
/// dm_control's time limit (s): 1000 control steps.
pub const TIME_LIMIT_S: f64 = 20.0;
/// Control steps per episode.
pub const CONTROL_STEPS: u32 = 1000;
/// Default control steps per env step (DMC Vision).
pub const DEFAULT_ACTION_REPEAT: u32 = 2;
/// The pixel task's camera (id 2 of the model).
pub const CAMERA: &str = "y";
/// Frame side (pixels).
pub const IMAGE_SIZE: usize = 64;
/// Observation shape of the pixel task: channels, height, width.
pub const OBS_SHAPE_CHW: [usize; 3] = [3, IMAGE_SIZE, IMAGE_SIZE];
/// Probability that a frame is blanked.
pub const BLANK_PROBABILITY: f64 = 0.5;
/// Environment variable naming the dm_control suite directory.
pub const SUITE_ENV: &str = "TCL_DMC_SUITE";

const BLANK_STREAM: u64 = 0xB1A2_C0DE;
const ACTIONS: usize = 12;
const STATE_OBS_DIM: usize = 78;

/// Which quadruped task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// `quadruped-walk`: dm_control's 78 state values.
    State,
    /// `quadruped-walk-pixels`: 64x64 RGB, blanked half the time.
    Pixels,
}

impl Variant {
    pub fn task(self) -> &'static str {
        match self {
            Variant::State => "quadruped-walk",
            Variant::Pixels => "quadruped-walk-pixels",
        }
    }
}

/// The dm_control suite directory: `$TCL_DMC_SUITE`, else the venv's
/// `dm_control/suite`.
pub fn suite_dir() -> PathBuf {
    super::dir_from_env(SUITE_ENV, || super::site_packages().join("dm_control").join("suite"))
}

/// `quadruped.xml` with dm_control's walk edits (see the module doc).
pub fn walk_xml(original: &str) -> Result<String, xml::XmlError> {
    let mut x = xml::strip_comments(original);
    let floor = TIME_LIMIT_S * WALK_SPEED; // dm_control: _DEFAULT_TIME_LIMIT * _WALK_SPEED
    x = xml::set_attribute(&x, "geom", "floor", "size", &format!("{floor} {floor} .5"))?;
    for wall in ["wall_px", "wall_py", "wall_nx", "wall_ny"] {
        x = xml::remove_element(&x, "geom", wall)?;
    }
    x = xml::remove_element(&x, "body", "ball")?;
    x = xml::remove_element(&x, "site", "target")?;
    x = xml::remove_element(&x, "geom", "terrain")?;
    let (x, _) = xml::remove_all(&x, "rangefinder")?;
    Ok(x)
}

/// The compiled walk model (cached per process; a copy per call).
pub fn walk_model(task: &str) -> Result<Box<MjModel>, EnvError> {
    let dir = suite_dir();
    let path = dir.join("quadruped.xml");
    super::cached_model(&format!("quadruped-walk:{}", dir.display()), || {
        let text = std::fs::read_to_string(&path).map_err(|_| super::missing_asset(task, &path, SUITE_ENV))?;
        let edited = walk_xml(&text).map_err(|e| EnvError::Backend {
            task: task.into(),
            message: format!("{} is not the dm_control quadruped model this env knows: {e}", path.display()),
        })?;
        // Named like the original so that ./common/*.xml resolve next to it.
        super::compile(task, super::ModelSource { path: &dir.join("quadruped_walk.xml"), text: Some(edited) })
    })
}

/// The renderer's visual edits for speed: no shadows, no multisampling,
/// a 64x64 offscreen buffer, a floor without reflection.
pub fn fast_visuals(model: &mut MjModel) {
    let vis = model.vis_mut();
    vis.quality.shadowsize = 0;
    vis.quality.offsamples = 0;
    vis.global.offwidth = IMAGE_SIZE as i32;
    vis.global.offheight = IMAGE_SIZE as i32;
    if let Some(floor) = model.name_to_id(MjtObjBase::mjOBJ_MATERIAL, "grid") {
        model.mat_reflectance_mut()[floor] = 0.0;
    }
}

/// dm_control's `rewards.tolerance` with the linear sigmoid and
/// `bounds = (lower, inf)`.
pub fn tolerance_linear_above(x: f64, lower: f64, margin: f64, value_at_margin: f64) -> f64 {
    if x >= lower {
        return 1.0;
    }
    let d = (lower - x) / margin;
    let scaled = d * (1.0 - value_at_margin);
    if scaled.abs() < 1.0 {
        1.0 - scaled
    } else {
        0.0
    }
}

/// Where the observed quantities live in `qpos`, `qvel`, `sensordata`.
#[derive(Debug, Clone)]
struct Layout {
    hinge_qpos: Vec<usize>,
    hinge_dof: Vec<usize>,
    torso: usize,
    velocimeter: usize,
    /// Start addresses of the gyro and accelerometer sensors, in sensor order.
    imu: Vec<usize>,
    /// Start addresses of the force and torque sensors, in sensor order.
    force_torque: Vec<usize>,
    root_qpos: usize,
}

impl Layout {
    fn new(task: &str, m: &MjModel) -> Result<Self, EnvError> {
        let mut hinge_qpos = Vec::new();
        let mut hinge_dof = Vec::new();
        for (j, t) in m.jnt_type().iter().enumerate() {
            if *t == MjtJoint::mjJNT_HINGE {
                hinge_qpos.push(m.jnt_qposadr()[j] as usize);
                hinge_dof.push(m.jnt_dofadr()[j] as usize);
            }
        }
        let sensors_of = |types: &[MjtSensor]| -> Vec<usize> {
            m.sensor_type()
                .iter()
                .enumerate()
                .filter(|(_, t)| types.contains(t))
                .map(|(i, _)| m.sensor_adr()[i] as usize)
                .collect()
        };
        let imu = sensors_of(&[MjtSensor::mjSENS_GYRO, MjtSensor::mjSENS_ACCELEROMETER]);
        let force_torque = sensors_of(&[MjtSensor::mjSENS_FORCE, MjtSensor::mjSENS_TORQUE]);
        let sensor = super::id_of(task, m, MjtObjBase::mjOBJ_SENSOR, "velocimeter")?;
        let root = super::id_of(task, m, MjtObjBase::mjOBJ_JOINT, "root")?;
        let layout = Layout {
            hinge_qpos,
            hinge_dof,
            torso: super::id_of(task, m, MjtObjBase::mjOBJ_BODY, "torso")?,
            velocimeter: m.sensor_adr()[sensor] as usize,
            imu,
            force_torque,
            root_qpos: m.jnt_qposadr()[root] as usize,
        };
        let dims = (layout.hinge_qpos.len(), m.na() as usize, layout.imu.len(), layout.force_torque.len(), m.nu() as usize);
        if dims != (16, 12, 2, 8, ACTIONS) {
            return Err(EnvError::Backend {
                task: task.into(),
                message: format!("unexpected quadruped model (hinges, activations, imu, force/torque sensors, actuators) = {dims:?}"),
            });
        }
        Ok(layout)
    }
}

fn state_layout() -> Vec<ObsField> {
    let inf = f32::INFINITY;
    vec![
        ObsField::new("egocentric_state", 44, -inf, inf),
        ObsField::new("torso_velocity", 3, -inf, inf),
        ObsField::scalar("torso_upright", -1.0, 1.0),
        ObsField::new("imu", 6, -inf, inf),
        ObsField::new("force_torque", 24, -inf, inf),
    ]
}

/// The options the quadruped tasks take.
pub const OPTIONS: &[TaskOption] = &[TaskOption::ActionRepeat];

/// The spec of a quadruped task with `options` (checked). Reads the model
/// (cached per process) for its sizes and control ranges; no simulation
/// state or renderer is made.
pub fn spec_with(variant: Variant, options: &EnvOptions) -> Result<EnvSpec, EnvError> {
    let task = variant.task();
    options.check(task, OPTIONS)?;
    let repeat = options.action_repeat.unwrap_or(DEFAULT_ACTION_REPEAT);
    if repeat == 0 || !CONTROL_STEPS.is_multiple_of(repeat) {
        return Err(EnvError::BadOption {
            task: task.into(),
            option: "action_repeat",
            reason: format!("{repeat} does not divide the episode's {CONTROL_STEPS} control steps"),
        });
    }
    let model = walk_model(task)?;
    env::apply_episode_limit(spec(variant, &model, repeat), options)
}

/// The spec of a quadruped task with `repeat` control steps per env step.
pub fn spec(variant: Variant, model: &MjModel, repeat: u32) -> EnvSpec {
    let inf = f32::INFINITY;
    let obs = match variant {
        Variant::State => state_layout(),
        Variant::Pixels => vec![ObsField::new("pixels", 3 * IMAGE_SIZE * IMAGE_SIZE, 0.0, 1.0)],
    };
    let mut info = vec!["upright".to_string(), "move".into(), "forward_velocity".into()];
    if variant == Variant::Pixels {
        info.push("blanked".into());
    }
    let (nq, nv, na) = (model.nq() as usize, model.nv() as usize, model.na() as usize);
    let range = model.actuator_ctrlrange();
    EnvSpec {
        name: variant.task().into(),
        obs,
        action_dim: ACTIONS,
        action_low: range.iter().map(|r| r[0] as f32).collect(),
        action_high: range.iter().map(|r| r[1] as f32).collect(),
        max_episode_steps: CONTROL_STEPS.div_ceil(repeat),
        control_period_s: CONTROL_TIMESTEP * repeat as f64,
        info,
        privileged: vec![ObsField::new("qpos", nq, -inf, inf), ObsField::new("qvel", nv, -inf, inf)],
        init_state: vec![
            ObsField::new("qpos", nq, -100.0, 100.0),
            ObsField::new("qvel", nv, -1000.0, 1000.0),
            ObsField::new("act", na, -10.0, 10.0),
        ],
    }
}

/// A quadruped walk environment (either variant).
pub struct Quadruped {
    spec: EnvSpec,
    variant: Variant,
    sim: Sim,
    layout: Layout,
    repeat: u32,
    substeps: usize,
    camera: Option<Camera>,
    blank: Rng,
    initial: Vec<f64>,
    clock: EpisodeClock,
}

impl std::fmt::Debug for Quadruped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Quadruped").field("task", &self.spec.name).field("repeat", &self.repeat).finish()
    }
}

impl Quadruped {
    pub fn new(variant: Variant, options: &EnvOptions) -> Result<Self, EnvError> {
        let task = variant.task();
        let spec = spec_with(variant, options)?;
        let repeat = options.action_repeat.unwrap_or(DEFAULT_ACTION_REPEAT);
        let model = walk_model(task)?;
        let layout = Layout::new(task, &model)?;
        let timestep = model.opt().timestep;
        let substeps = (CONTROL_TIMESTEP / timestep).round() as usize;
        if substeps == 0 || ((CONTROL_TIMESTEP / timestep) - substeps as f64).abs() > 1e-8 {
            return Err(EnvError::Backend {
                task: task.into(),
                message: format!("the control timestep {CONTROL_TIMESTEP} s is not a multiple of the physics timestep {timestep} s"),
            });
        }
        super::id_of(task, &model, MjtObjBase::mjOBJ_CAMERA, CAMERA)?;
        let clock = EpisodeClock::new(spec.max_episode_steps);
        Ok(Quadruped {
            spec,
            variant,
            sim: Sim::new(model),
            layout,
            repeat,
            substeps,
            camera: None,
            blank: Rng::seed_from(0),
            initial: Vec::new(),
            clock,
        })
    }

    /// Control steps per env step.
    pub fn action_repeat(&self) -> u32 {
        self.repeat
    }

    /// The simulation state `qpos` (23: root position and quaternion, then
    /// the 16 hinges: yaw, pitch, knee, ankle per leg), for comparisons with dm_control.
    pub fn qpos(&self) -> &[f64] {
        self.sim.qpos()
    }

    fn backend(&self, message: String) -> EnvError {
        EnvError::Backend { task: self.spec.name.clone(), message }
    }

    /// dm_control's `Physics.step(n)` with `legacy_step=True`.
    fn physics_step(&mut self) {
        if self.sim.model_opt().integrator == MjtIntegrator::mjINT_RK4 as i32 {
            for _ in 0..self.substeps {
                self.sim.step();
            }
        } else {
            self.sim.step2();
            for _ in 1..self.substeps {
                self.sim.step();
            }
        }
        self.sim.step1();
    }

    fn torso_upright(&self) -> f64 {
        self.sim.xmat()[self.layout.torso][8]
    }

    fn forward_velocity(&self) -> f64 {
        self.sim.sensordata()[self.layout.velocimeter]
    }

    /// (upright, move) of the current state.
    fn reward_terms(&self) -> (f64, f64) {
        let upright = tolerance_linear_above(self.torso_upright(), 1.0, 2.0, 0.0);
        let mv = tolerance_linear_above(self.forward_velocity(), WALK_SPEED, WALK_SPEED, 0.5);
        (upright, mv)
    }

    /// dm_control's flattened walk observation (78 values).
    pub fn state_observation(&self) -> Vec<f32> {
        let (q, v, s) = (self.sim.qpos(), self.sim.qvel(), self.sim.sensordata());
        let mut o = Vec::with_capacity(STATE_OBS_DIM);
        o.extend(self.layout.hinge_qpos.iter().map(|&i| q[i] as f32));
        o.extend(self.layout.hinge_dof.iter().map(|&i| v[i] as f32));
        super::push_f32(&mut o, self.sim.act());
        super::push_f32(&mut o, &s[self.layout.velocimeter..self.layout.velocimeter + 3]);
        o.push(self.torso_upright() as f32);
        for &a in &self.layout.imu {
            super::push_f32(&mut o, &s[a..a + 3]);
        }
        for &a in &self.layout.force_torque {
            o.extend(s[a..a + 3].iter().map(|x| x.asinh() as f32));
        }
        o
    }

    /// The observation; for pixels also whether the frame was blanked.
    fn observe(&mut self) -> Result<(Vec<f32>, bool), EnvError> {
        match self.variant {
            Variant::State => Ok((self.state_observation(), false)),
            Variant::Pixels => {
                let n = 3 * IMAGE_SIZE * IMAGE_SIZE;
                if self.blank.unit() < BLANK_PROBABILITY {
                    return Ok((vec![0.0; n], true));
                }
                let camera = self.camera.as_mut().expect("pixel task has a camera");
                let frame = camera.frame(self.sim.qpos()).map_err(|e| EnvError::Backend { task: self.spec.name.clone(), message: e.to_string() })?;
                let mut obs = Vec::with_capacity(n);
                render::push_chw(&mut obs, &frame);
                Ok((obs, false))
            }
        }
    }

    fn info(&self, blanked: bool) -> Info {
        let (upright, mv) = self.reward_terms();
        let mut scalars = vec![upright, mv, self.forward_velocity()];
        if self.variant == Variant::Pixels {
            scalars.push(if blanked { 1.0 } else { 0.0 });
        }
        let mut privileged = Vec::with_capacity(self.spec.privileged_dim());
        super::push_f32(&mut privileged, self.sim.qpos());
        super::push_f32(&mut privileged, self.sim.qvel());
        Info { scalars, privileged }
    }

    /// Puts the torso at height `z` with orientation `quat`, everything
    /// else at its reset value, as in one try of dm_control's
    /// `_find_non_contacting_height`; returns the number of contacts.
    fn place(&mut self, z: f64, quat: &[f64; 4]) -> i32 {
        self.sim.reset();
        let r = self.layout.root_qpos;
        let q = self.sim.qpos_mut();
        q[r..r + 3].copy_from_slice(&[0.0, 0.0, z]);
        q[r + 3..r + 7].copy_from_slice(quat);
        super::forward_without_actuation(&mut self.sim);
        self.sim.ncon()
    }

    /// Starts the pixel task's renderer (on the first reset, so that a
    /// process that only reads the spec needs no OpenGL).
    fn ensure_camera(&mut self) -> Result<(), EnvError> {
        if self.variant != Variant::Pixels || self.camera.is_some() {
            return Ok(());
        }
        let task = self.spec.name.clone();
        let mut visual = MjModel::clone(self.sim.model());
        fast_visuals(&mut visual);
        let cam = super::id_of(&task, &visual, MjtObjBase::mjOBJ_CAMERA, CAMERA)?;
        let camera = Camera::start(visual, cam, IMAGE_SIZE, IMAGE_SIZE).map_err(|e| match e {
            render::RenderError::Unavailable(_) => EnvError::Unavailable { task, message: e.to_string() },
            render::RenderError::Failed(_) => EnvError::Backend { task, message: e.to_string() },
        })?;
        self.camera = Some(camera);
        Ok(())
    }

    fn start(&mut self, seed: u64) -> Result<Reset, EnvError> {
        self.ensure_camera()?;
        // dm_control's outer reset_context exit.
        super::forward_without_actuation(&mut self.sim);
        let mut initial = Vec::with_capacity(self.spec.init_state_dim());
        initial.extend_from_slice(self.sim.qpos());
        initial.extend_from_slice(self.sim.qvel());
        initial.extend_from_slice(self.sim.act());
        self.initial = initial;
        self.blank = Rng::seed_stream(seed, BLANK_STREAM);
        self.clock.start();
        let (obs, blanked) = self.observe()?;
        Ok(Reset { obs, info: self.info(blanked) })
    }
}

impl Env for Quadruped {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// A random orientation from 4 standard normals of the seed, at the
    /// lowest 1 cm step above z = 0 where nothing touches.
    fn reset(&mut self, seed: u64) -> Result<Reset, EnvError> {
        let mut rng = Rng::seed_from(seed);
        let mut quat = [rng.normal(), rng.normal(), rng.normal(), rng.normal()];
        let norm = quat.iter().map(|x| x * x).sum::<f64>().sqrt();
        quat.iter_mut().for_each(|x| *x /= norm);
        let mut z = 0.0;
        let mut attempts = 0;
        while self.place(z, &quat) > 0 {
            z += 0.01;
            attempts += 1;
            if attempts > 10_000 {
                return Err(self.backend("no non-contacting height found for the initial orientation".into()));
            }
        }
        self.start(seed)
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check_running(&self.spec.name)?;
        let a = clip_action::<ACTIONS>(&self.spec, action)?;
        let mut reward = 0.0;
        for _ in 0..self.repeat {
            for (c, &u) in self.sim.ctrl_mut().iter_mut().zip(&a) {
                *c = u as f64;
            }
            self.physics_step();
            let (upright, mv) = self.reward_terms();
            reward += upright * mv;
        }
        let truncated = self.clock.tick(false);
        let (obs, blanked) = self.observe()?;
        Ok(Step { obs, reward: reward as f32, terminated: false, truncated, info: self.info(blanked), cut: false })
    }

    /// State `[qpos (23), qvel (22), act (12)]` set inside a reset (as
    /// `with physics.reset_context(): ...` in dm_control); the seed draws
    /// the blanking of the pixel task.
    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Reset, EnvError> {
        env::check_init_state(&self.spec, state)?;
        let (nq, nv) = (self.sim.qpos().len(), self.sim.qvel().len());
        self.sim.reset();
        super::forward_without_actuation(&mut self.sim);
        self.sim.qpos_mut().copy_from_slice(&state[..nq]);
        self.sim.qvel_mut().copy_from_slice(&state[nq..nq + nv]);
        self.sim.act_mut().copy_from_slice(&state[nq + nv..]);
        self.start(seed)
    }

    fn initial_state(&self) -> Option<Vec<f64>> {
        (!self.initial.is_empty()).then(|| self.initial.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerance_matches_dm_control_linear_sigmoid() {
        // upright: (1 + zz) / 2 below 1, 1 at or above.
        assert_eq!(tolerance_linear_above(1.0, 1.0, 2.0, 0.0), 1.0);
        assert!((tolerance_linear_above(0.0, 1.0, 2.0, 0.0) - 0.5).abs() < 1e-15);
        assert_eq!(tolerance_linear_above(-1.0, 1.0, 2.0, 0.0), 0.0);
        // move: 1 at >= 0.5 m/s, 0.5 at standstill, 0 at -0.5 m/s.
        assert_eq!(tolerance_linear_above(0.7, 0.5, 0.5, 0.5), 1.0);
        assert!((tolerance_linear_above(0.0, 0.5, 0.5, 0.5) - 0.5).abs() < 1e-15);
        assert!((tolerance_linear_above(0.25, 0.5, 0.5, 0.5) - 0.75).abs() < 1e-15);
        assert_eq!(tolerance_linear_above(-0.5, 0.5, 0.5, 0.5), 0.0);
        assert_eq!(tolerance_linear_above(-3.0, 0.5, 0.5, 0.5), 0.0);
    }

    #[test]
    fn walk_edits_remove_what_dm_control_removes() {
        let original = r#"<mujoco><worldbody>
            <geom name="floor" type="plane" size="15 15 .5" material="grid"/>
            <geom name="wall_px" class="wall"/><geom name="wall_py" class="wall"/>
            <geom name="wall_nx" class="wall"/><geom name="wall_ny" class="wall"/>
            <site name="target" type="cylinder"/>
            <geom name="terrain" type="hfield" hfield="terrain"/>
            <body name="torso"><site name="rf_00"/></body>
            <body name="ball" pos="0 0 3"><freejoint name="ball_root"/><geom name="ball" size=".15"/></body>
          </worldbody>
          <sensor><velocimeter name="velocimeter" site="torso"/><rangefinder name="rf_00" site="rf_00"/></sensor></mujoco>"#;
        let x = walk_xml(original).unwrap();
        assert!(x.contains(r#"size="10 10 .5""#), "{x}");
        for gone in ["wall_", "\"target\"", "terrain\"", "ball_root", "<rangefinder"] {
            assert!(!x.contains(gone), "{gone} left in {x}");
        }
        assert!(x.contains("velocimeter") && x.contains("name=\"rf_00\"/>"), "sites stay, sensors go: {x}");
    }
}
