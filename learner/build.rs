//! Lets the crate's own test, example and bench binaries run without
//! LD_LIBRARY_PATH: an rpath to the libtorch that torch-sys linked against,
//! and torch_cuda kept as a needed library so a GPU is found where present
//! (the same scheme as deploy/build.rs uses for the `tcl` binary).

fn main() {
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
