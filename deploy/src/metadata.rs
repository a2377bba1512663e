//! Run metadata: what produced a run, appended to `runs/<run>/metadata.toml`
//! as one `[[launch]]` table per launch (a resumed run gets a second one):
//! the code's git commit and dirty flag (at build time), the `tcl` version,
//! the command line, the host, the CPU's vector instruction sets, and the
//! libtorch and MuJoCo versions.

use anyhow::{Context, Result};
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// One launch's metadata.
#[derive(Debug, Clone, Serialize)]
pub struct LaunchMetadata {
    pub started_unix_s: u64,
    pub tcl_version: &'static str,
    pub git_commit: &'static str,
    pub git_dirty: bool,
    pub command_line: Vec<String>,
    pub host: String,
    pub cpu_model: String,
    /// The bf16 / AVX-512 / AMX flags the CPU reports (of `/proc/cpuinfo`).
    pub cpu_flags: Vec<String>,
    pub libtorch_version: &'static str,
    pub mujoco_version: &'static str,
}

/// The command line with the program named by its file name alone: where
/// the binary lies on one machine says nothing about the run (and a kept
/// run's metadata travels to other machines).
fn command_line(args: impl Iterator<Item = String>) -> Vec<String> {
    args.enumerate()
        .map(|(k, a)| if k == 0 { std::path::Path::new(&a).file_name().map_or(a.clone(), |f| f.to_string_lossy().into_owned()) } else { a })
        .collect()
}

/// The host's name.
pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into the buffer we own.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr() as *mut libc::c_char, buf.len()) };
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    if rc == 0 { String::from_utf8_lossy(&buf[..end]).into_owned() } else { "unknown".into() }
}

/// CPU flags that decide the learner's speed (bf16 matrix products).
pub const VECTOR_FLAGS: &[&str] = &["avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile", "amx_int8"];

/// The model name and the [`VECTOR_FLAGS`] present, from `/proc/cpuinfo` text.
pub fn cpu_from_cpuinfo(text: &str) -> (String, Vec<String>) {
    let field = |name: &str| text.lines().find(|l| l.starts_with(name)).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_string());
    let model = field("model name").unwrap_or_else(|| "unknown".into());
    let flags = field("flags").unwrap_or_default();
    let have: Vec<&str> = flags.split_whitespace().collect();
    (model, VECTOR_FLAGS.iter().filter(|f| have.contains(f)).map(|f| f.to_string()).collect())
}

impl LaunchMetadata {
    /// This process's metadata, now.
    pub fn now() -> LaunchMetadata {
        let (cpu_model, cpu_flags) = cpu_from_cpuinfo(&std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default());
        LaunchMetadata {
            started_unix_s: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
            tcl_version: env!("CARGO_PKG_VERSION"),
            git_commit: env!("TCL_GIT_COMMIT"),
            git_dirty: env!("TCL_GIT_DIRTY") == "true",
            command_line: command_line(std::env::args()),
            host: hostname(),
            cpu_model,
            cpu_flags,
            libtorch_version: env!("TCL_LIBTORCH_VERSION"),
            mujoco_version: actor::mujoco::version(),
        }
    }

    /// Appends this launch to the run's `metadata.toml`.
    pub fn append_to(&self, path: &Path) -> Result<()> {
        #[derive(Serialize)]
        struct One<'a> {
            launch: [&'a LaunchMetadata; 1],
        }
        let text = toml::to_string(&One { launch: [self] }).context("metadata as TOML")?;
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).with_context(|| format!("open {}", path.display()))?;
        f.write_all(format!("{text}\n").as_bytes()).with_context(|| format!("write {}", path.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_names_the_program_without_its_directory() {
        let args = ["/some/where/target/release/tcl", "launch", "/data/c.toml"].map(String::from);
        assert_eq!(command_line(args.into_iter()), ["tcl", "launch", "/data/c.toml"]);
    }

    #[test]
    fn cpu_flags_are_read_from_cpuinfo() {
        let text = "processor\t: 0\nmodel name\t: Example CPU @ 2GHz\nflags\t\t: fpu avx2 fma avx512f avx512_bf16 amx_bf16 amx_tile\n";
        let (model, flags) = cpu_from_cpuinfo(text);
        assert_eq!(model, "Example CPU @ 2GHz");
        assert_eq!(flags, ["avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"]);
    }

    #[test]
    fn launches_append_and_read_back_as_toml() {
        let p = std::env::temp_dir().join(format!("tcl-meta-{}.toml", std::process::id()));
        let _ = std::fs::remove_file(&p);
        let m = LaunchMetadata::now();
        m.append_to(&p).unwrap();
        m.append_to(&p).unwrap();
        let v: toml::Value = toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        let launches = v["launch"].as_array().unwrap();
        assert_eq!(launches.len(), 2);
        assert_eq!(launches[0]["git_commit"].as_str().unwrap().len(), 40, "{v}");
        assert!(launches[0]["libtorch_version"].as_str().unwrap().starts_with("2."), "{v}");
        assert!(launches[0]["mujoco_version"].as_str().unwrap().starts_with("3."), "{v}");
        std::fs::remove_file(&p).unwrap();
    }
}
