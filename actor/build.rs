//! Gives the crate's binaries, examples and test binaries an rpath to the
//! directory holding `libmujoco.so` (`MUJOCO_DYNAMIC_LINK_DIR`, which the
//! workspace's `.cargo/config.toml` points at `.venv/mujoco-link`), so they
//! run without `LD_LIBRARY_PATH`. mujoco-rs links the library but its rpath
//! does not reach the final binaries.

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
