//! One live process per role of a run: a second replay, learner, actor i
//! or launcher of the same run id is refused instead of attaching beside
//! the first; and one writer per run directory and checkpoint. Each hold is
//! an exclusive `flock` on a lock file, so the kernel releases it however
//! the holder ends (kill -9 included) and a restarted process takes it at
//! once; the file holds the holder's pid for the error message. Roles lock
//! `<temp dir>/tcl-roles-<uid>/<run-id>/<role>.lock`.

use super::TransportError;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// An exclusive hold, released on drop or exit.
#[derive(Debug)]
pub struct RoleLock {
    _file: std::fs::File,
}

fn role_path(run_id: &str, role: &str) -> PathBuf {
    let role: String = role.chars().map(|c| if c.is_ascii_alphanumeric() || "_.-".contains(c) { c } else { '_' }).collect();
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    // A run id is a name of [A-Za-z0-9_.-]; `.` and `..` stay names here.
    let run = if run_id.chars().all(|c| c == '.') { format!("_{run_id}") } else { run_id.to_string() };
    // Roles are per iceoryx2 domain (two domains on one machine are two hosts).
    let dir = std::env::temp_dir().join(format!("tcl-roles-{uid}"));
    let dir = match super::domain::domain() {
        Some(d) => dir.join(format!("domain-{d}")),
        None => dir,
    };
    dir.join(run).join(format!("{role}.lock"))
}

/// Takes the lock on `path`; `Err(Ok(holder))` when another process holds it.
fn take(path: &Path) -> Result<RoleLock, Result<String, String>> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Err(e.to_string()))?;
    }
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| Err(e.to_string()))?;
    // SAFETY: flock on a descriptor this function owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let err = std::io::Error::last_os_error();
        if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
            let mut pid = String::new();
            let _ = file.read_to_string(&mut pid);
            let pid = pid.trim();
            return Err(Ok(if pid.is_empty() { "unknown".into() } else { pid.to_string() }));
        }
        return Err(Err(err.to_string()));
    }
    let mine = std::process::id().to_string();
    let _ = file.set_len(0).and_then(|_| file.rewind()).and_then(|_| file.write_all(mine.as_bytes()));
    Ok(RoleLock { _file: file })
}

impl RoleLock {
    /// Takes `role` of the run `run_id`, or says which live process holds it.
    pub fn acquire(run_id: &str, role: &str) -> Result<RoleLock, TransportError> {
        let path = role_path(run_id, role);
        take(&path).map_err(|e| match e {
            Ok(holder) => TransportError::RoleTaken { run_id: run_id.into(), role: role.into(), holder },
            Err(msg) => TransportError::RoleLock { path: path.display().to_string(), msg },
        })
    }

    /// Takes the lock file `path`, which guards `what` (a run directory, a
    /// checkpoint), or says which live process holds it.
    pub fn at(path: &Path, what: &str) -> Result<RoleLock, TransportError> {
        take(path).map_err(|e| match e {
            Ok(holder) => TransportError::Held { what: what.into(), path: path.display().to_string(), holder },
            Err(msg) => TransportError::RoleLock { path: path.display().to_string(), msg },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_role_has_one_holder_and_is_free_again_when_it_goes() {
        let run = format!("role-lock-test-{}", std::process::id());
        let first = RoleLock::acquire(&run, "replay").unwrap();
        let e = RoleLock::acquire(&run, "replay").unwrap_err();
        assert!(e.to_string().contains(&std::process::id().to_string()) && e.to_string().contains("replay"), "{e}");
        // Other roles and runs are independent (a dotted run id and role
        // do not meet: each run has its own directory).
        let _learner = RoleLock::acquire(&run, "learner").unwrap();
        let _other = RoleLock::acquire(&format!("{run}.b"), "replay").unwrap();
        let _dotted = RoleLock::acquire(&run, "b.replay").unwrap();
        drop(first);
        let _again = RoleLock::acquire(&run, "replay").unwrap();
        // A lock file of a directory.
        let dir = std::env::temp_dir().join(format!("role-lock-dir-{}", std::process::id()));
        let held = RoleLock::at(&dir.join(".lock"), "run directory").unwrap();
        let e = RoleLock::at(&dir.join(".lock"), "run directory").unwrap_err();
        assert!(e.to_string().contains("run directory") && e.to_string().contains(".lock"), "{e}");
        drop(held);
        RoleLock::at(&dir.join(".lock"), "run directory").unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
