//! Links the `tcl` binary so it runs without LD_LIBRARY_PATH and finds CUDA
//! where a GPU is present (see build_support/link.rs).

#[path = "../build_support/link.rs"]
mod link;

fn main() {
    link::link_libtorch();
    link::rpath_mujoco();
}
