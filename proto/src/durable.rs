//! Durable file replacement: a file is replaced whole or not at all, and
//! once a call returns what it wrote survives a crash of the process or
//! the machine. Every state file of a run (checkpoint manifests, acting
//! snapshots, `versions`, `progress.toml`) is written this way.
//!
//! The new content goes to a temporary file beside the target whose name
//! is unique to the process and the call (two writers of one target never
//! share it), is fsynced, renamed over the target (atomic on POSIX), and the
//! directory is fsynced so the rename itself is on disk.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A temporary path beside `path`: `.<name>.tmp-<pid>-<n>`.
pub fn temp_path(path: &Path) -> PathBuf {
    static CALLS: AtomicU64 = AtomicU64::new(0);
    let n = CALLS.fetch_add(1, Ordering::Relaxed);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}-{n}", std::process::id()))
}

/// Fsyncs a directory (so renames and creations in it are durable).
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    std::fs::File::open(dir)?.sync_all()
}

/// Makes the finished file `tmp` durable and renames it over `path`.
/// On an error `tmp` is removed and `path` is as it was.
pub fn commit(tmp: &Path, path: &Path) -> std::io::Result<()> {
    let done = std::fs::OpenOptions::new().write(true).open(tmp).and_then(|f| f.sync_all()).and_then(|_| std::fs::rename(tmp, path));
    if let Err(e) = done {
        let _ = std::fs::remove_file(tmp);
        return Err(e);
    }
    sync_dir(path.parent().unwrap_or(Path::new(".")))
}

/// Replaces `path` with `bytes` durably (see the module docs).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temp_path(path);
    let written = std::fs::File::create(&tmp).and_then(|mut f| f.write_all(bytes));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    commit(&tmp, path)
}

/// Replaces `path` with what `write` puts into the temporary path it is
/// given (for writers that take a path, such as safetensors).
pub fn replace_with<E: From<std::io::Error>>(path: &Path, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E> {
    let tmp = temp_path(path);
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(commit(&tmp, path)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_files_and_leaves_no_temporaries() {
        let dir = std::env::temp_dir().join(format!("tcl-durable-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("state.toml");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_ne!(temp_path(&p), temp_path(&p), "each call its own temporary");
        // A writer that fails leaves the old content and no temporary.
        let e = replace_with(&p, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(e.is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        // A missing directory is an error, not a panic.
        assert!(write_atomic(&dir.join("no/such/dir/x"), b"x").is_err());
        let names: Vec<String> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["state.toml"], "{names:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
