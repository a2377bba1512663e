//! Links the `tcl` binary so it runs without LD_LIBRARY_PATH: rpaths to the
//! project venv's libtorch (and MuJoCo), and torch_cuda kept as a needed
//! library so CUDA is found where a GPU is present (tch-rs #980, #907).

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
    if let Ok(mj) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{mj}");
    }
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
}
