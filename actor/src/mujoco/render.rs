//! Headless RGB frames of a MuJoCo model from a fixed camera: mujoco-rs'
//! offscreen renderer (EGL; on a machine without a GPU, Mesa's llvmpipe)
//! running on a thread of its own.
//!
//! Why a thread: an OpenGL context is current on one thread and mujoco-rs'
//! renderer is `!Send`, while an [`crate::Env`] must be `Send` (an actor
//! moves envs to worker threads). The [`Camera`] owns a render thread
//! holding the context, a copy of the model and its own `MjData`; a frame
//! request carries `qpos`, the thread runs the position-dependent stages
//! (`mj_fwdKinematics`: kinematics, centre of mass, cameras and lights,
//! tendons) and renders. The frame is exactly what rendering the stepping
//! `MjData` would give, since the scene depends only on those quantities.
//!
//! A machine without EGL (or without Mesa's EGL vendor and DRI drivers)
//! gets [`RenderError::Unavailable`], which names the Debian packages.

use std::sync::mpsc;
use std::thread::JoinHandle;

use mujoco_rs::prelude::{MjData, MjModel, MjvCamera};
use mujoco_rs::renderer::{MjRenderer, RendererError};

/// The Debian packages that provide headless EGL rendering (the GL
/// dispatch library, Mesa's EGL vendor, Mesa's drivers incl. llvmpipe).
pub const DEBIAN_PACKAGES: &str = "libegl1 libegl-mesa0 libgl1-mesa-dri";

/// Why no frame came.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RenderError {
    #[error(
        "no offscreen OpenGL renderer: {0}; headless rendering needs EGL with Mesa, from the Debian packages \
         {DEBIAN_PACKAGES} (scripts/setup.sh installs them: apt-get install {DEBIAN_PACKAGES})"
    )]
    Unavailable(String),
    #[error("rendering failed: {0}")]
    Failed(String),
}

/// One frame of `model` at `qpos` from its camera named `side` (a
/// picture for people: `tcl env render`), on a render thread started for it.
pub fn side_view(task: &str, model: &MjModel, qpos: &[f64], width: usize, height: usize) -> Result<Vec<u8>, crate::EnvError> {
    use mujoco_rs::prelude::MjtObjBase;
    let unavailable = |message: String| crate::EnvError::Unavailable { task: task.into(), message };
    let camera = model.name_to_id(MjtObjBase::mjOBJ_CAMERA, "side").ok_or_else(|| unavailable("the model has no camera named 'side'".into()))?;
    let mut cam = Camera::start(MjModel::clone(model), camera, width, height).map_err(|e| unavailable(e.to_string()))?;
    cam.frame(qpos).map_err(|e| unavailable(e.to_string()))
}

/// What the render thread is asked to draw: the model's joint positions.
struct Job {
    qpos: Vec<f64>,
}

/// A fixed camera on a model, rendering `width` x `height` RGB frames on
/// its own thread.
pub struct Camera {
    jobs: Option<mpsc::Sender<Job>>,
    frames: mpsc::Receiver<Result<Vec<u8>, RenderError>>,
    worker: Option<JoinHandle<()>>,
    width: usize,
    height: usize,
}

impl std::fmt::Debug for Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Camera").field("width", &self.width).field("height", &self.height).finish()
    }
}

impl Camera {
    /// Starts a render thread for `model` (its visual settings as given:
    /// the offscreen buffer must be at least `width` x `height`) seen from
    /// the model's camera `camera_id`.
    pub fn start(model: MjModel, camera_id: usize, width: usize, height: usize) -> Result<Camera, RenderError> {
        if camera_id >= model.ncam() as usize {
            return Err(RenderError::Failed(format!("camera {camera_id} does not exist (the model has {})", model.ncam())));
        }
        let (job_tx, job_rx) = mpsc::channel::<Job>();
        let (frame_tx, frame_rx) = mpsc::channel();
        let worker = std::thread::Builder::new()
            .name("tcl-render".into())
            .spawn(move || serve(model, camera_id, width, height, job_rx, frame_tx))
            .map_err(|e| RenderError::Failed(format!("cannot start the render thread: {e}")))?;
        // The thread first reports whether the renderer came up.
        match frame_rx.recv() {
            Ok(Ok(_)) => Ok(Camera { jobs: Some(job_tx), frames: frame_rx, worker: Some(worker), width, height }),
            Ok(Err(e)) => {
                let _ = worker.join();
                Err(e)
            }
            Err(_) => {
                let _ = worker.join();
                Err(RenderError::Failed("the render thread stopped while starting".into()))
            }
        }
    }

    /// The frame at joint positions `qpos`: `height` rows from the top,
    /// each `width` pixels of R, G, B bytes (HWC).
    pub fn frame(&mut self, qpos: &[f64]) -> Result<Vec<u8>, RenderError> {
        let stopped = || RenderError::Failed("the render thread has stopped".into());
        self.jobs.as_ref().ok_or_else(stopped)?.send(Job { qpos: qpos.to_vec() }).map_err(|_| stopped())?;
        self.frames.recv().map_err(|_| stopped())?
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        self.jobs.take(); // the thread's loop ends when its job channel closes
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

/// The render thread: sets up the context (reporting success or why not),
/// then renders a frame per job until the job channel closes.
fn serve(
    model: MjModel,
    camera_id: usize,
    width: usize,
    height: usize,
    jobs: mpsc::Receiver<Job>,
    frames: mpsc::Sender<Result<Vec<u8>, RenderError>>,
) {
    let built = MjRenderer::builder()
        .width(width as u32)
        .height(height as u32)
        .camera(MjvCamera::new_fixed(camera_id))
        .build(&model);
    let mut renderer = match built {
        Ok(r) => r,
        Err(e) => {
            // No EGL display, device, config or context: a missing package.
            let unavailable = matches!(e, RendererError::GlutinError(_));
            let message = describe(&e);
            let _ = frames.send(Err(if unavailable { RenderError::Unavailable(message) } else { RenderError::Failed(message) }));
            return;
        }
    };
    let mut data = MjData::new(Box::new(model));
    if frames.send(Ok(Vec::new())).is_err() {
        return;
    }
    for job in jobs {
        let result = (|| {
            if job.qpos.len() != data.qpos().len() {
                return Err(format!("qpos has {} values, the model {}", job.qpos.len(), data.qpos().len()));
            }
            data.qpos_mut().copy_from_slice(&job.qpos);
            data.forward_kinematics();
            renderer.sync_data(&mut data).map_err(|e| describe(&e))?;
            renderer.render().map_err(|e| describe(&e))?;
            renderer.rgb_flat().map(|rgb| rgb.to_vec()).ok_or_else(|| "RGB rendering is off".to_string())
        })();
        if frames.send(result.map_err(RenderError::Failed)).is_err() {
            return;
        }
    }
}

/// A renderer error with its cause (mujoco-rs' `Display` omits it).
fn describe(e: &RendererError) -> String {
    match std::error::Error::source(e) {
        Some(cause) => format!("{e}: {cause}"),
        None => e.to_string(),
    }
}

/// An HWC RGB frame as `[0, 1]` floats in CHW order (all red values row by
/// row, then green, then blue), appended to `out`.
pub fn push_chw(out: &mut Vec<f32>, hwc: &[u8]) {
    let pixels = hwc.len() / 3;
    out.reserve(hwc.len());
    for c in 0..3 {
        out.extend((0..pixels).map(|i| hwc[3 * i + c] as f32 / 255.0));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chw_layout_puts_channels_in_planes() {
        // 2 pixels: (255, 0, 51) and (0, 255, 102).
        let mut out = Vec::new();
        push_chw(&mut out, &[255, 0, 51, 0, 255, 102]);
        assert_eq!(out, [1.0, 0.0, 0.0, 1.0, 0.2, 0.4]);
    }
}
