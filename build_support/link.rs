//! Link arguments the workspace's build scripts share (each includes this
//! file with `#[path]`): link args reach only the crate that emits them, so
//! every crate with binaries of its own emits them itself.
#![allow(dead_code)] // each build script uses what its crate needs

/// An rpath to the libtorch torch-sys linked against, and torch (with
/// torch_cuda where it exists) kept as needed libraries, so binaries run
/// without LD_LIBRARY_PATH and find a GPU where present (tch-rs #980, #907).
pub fn link_libtorch() {
    let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") else {
        panic!("torch-sys did not report its libtorch dir: run `scripts/setup.sh` first");
    };
    println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    if std::path::Path::new(&lib).join("libtorch_cuda.so").exists() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-L{lib},-ltorch_cuda,-ltorch,--as-needed");
    } else {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-L{lib},-ltorch,--as-needed");
    }
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
}

/// An rpath to the directory holding `libmujoco.so`
/// (`MUJOCO_DYNAMIC_LINK_DIR`, which `.cargo/config.toml` points at
/// `.venv/mujoco-link`); mujoco-rs links the library but its rpath does not
/// reach the final binaries.
pub fn rpath_mujoco() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
