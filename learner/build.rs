//! Lets the crate's own test, example and bench binaries run without
//! LD_LIBRARY_PATH (see build_support/link.rs).

#[path = "../build_support/link.rs"]
mod link;

fn main() {
    link::link_libtorch();
}
