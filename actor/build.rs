//! Gives the crate's binaries, examples and test binaries an rpath to
//! `libmujoco.so`, so they run without LD_LIBRARY_PATH (see
//! build_support/link.rs).

#[path = "../build_support/link.rs"]
mod link;

fn main() {
    link::rpath_mujoco();
}
