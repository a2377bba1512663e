//! The quadruped tasks' bad environments, as typed errors that say what to
//! install: missing dm_control assets name the path and `scripts/setup.sh`;
//! on a machine without a usable EGL renderer the pixel task's first reset
//! fails with an error naming the Debian packages (simulated by pointing libglvnd at no EGL vendor, which is what
//! a machine without `libegl-mesa0` looks like), while the state task still
//! works. One test, alone in its binary: it changes the process environment.

use actor::{make_env, EnvError, EnvOptions};

#[test]
fn missing_assets_and_a_missing_renderer_say_what_to_install() {
    std::env::set_var(actor::mujoco::quadruped::SUITE_ENV, "/nonexistent/suite");
    for task in ["quadruped-walk", "quadruped-walk-pixels"] {
        let err = make_env(task, &EnvOptions::default()).err().unwrap();
        assert!(matches!(err, EnvError::Unavailable { .. }), "{task}: {err:?}");
        let msg = err.to_string();
        for part in ["/nonexistent/suite/quadruped.xml", "scripts/setup.sh", "TCL_DMC_SUITE"] {
            assert!(msg.contains(part), "{task}: '{part}' missing from: {msg}");
        }
    }
    std::env::remove_var(actor::mujoco::quadruped::SUITE_ENV);

    if actor::python::venv_python().is_none() {
        eprintln!("SKIPPED renderer check: no venv (no assets) at {}", actor::python::venv_dir().display());
        return;
    }
    // No EGL vendor library: libEGL finds no implementation.
    std::env::set_var("__EGL_VENDOR_LIBRARY_FILENAMES", "/nonexistent/egl_vendor.json");
    // The spec needs no renderer; the first reset starts it and fails.
    let mut pixels = make_env("quadruped-walk-pixels", &EnvOptions::default()).unwrap();
    assert_eq!(pixels.spec().obs_dim(), 3 * 64 * 64);
    let err = pixels.reset(0).expect_err("no renderer without an EGL vendor");
    assert!(matches!(err, EnvError::Unavailable { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("libegl1 libegl-mesa0 libgl1-mesa-dri"), "{msg}");
    eprintln!("renderer unavailable: {msg}");
    assert!(matches!(pixels.step(&[0.0; 12]), Err(EnvError::NeedsReset { .. })), "no episode started");
    let mut state = make_env("quadruped-walk", &EnvOptions::default()).unwrap();
    state.reset(0).unwrap();
    state.step(&[0.0; 12]).unwrap();
}
