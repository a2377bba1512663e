//! Snapshot versions that only grow, also across a learner crash: actors
//! adopt only a version above the one they hold, and a learner restored
//! from an older checkpoint has lost count of what it published since. So
//! versions are reserved in blocks, their end written to `versions` next to
//! the checkpoint before any of them is used; a restarted learner starts
//! past the last reserved block.

use crate::error::{LearnerError, Result};
use std::path::{Path, PathBuf};

/// Versions a learner reserves at a time in its checkpoint directory.
pub const VERSION_BLOCK: u64 = 1000;
/// The file that holds the reserved versions' end.
pub const VERSIONS_FILE: &str = "versions";

/// The next snapshot version, persisted in blocks.
pub struct Versions {
    path: Option<PathBuf>,
    next: u64,
    reserved: u64,
}

fn io(path: &Path, source: std::io::Error) -> LearnerError {
    LearnerError::Io { path: path.to_owned(), source }
}

impl Versions {
    /// Starts at `floor` or past what an earlier learner of this run reserved.
    pub fn open(dir: Option<&Path>, floor: u64) -> Result<Versions> {
        let path = dir.map(|d| d.join(VERSIONS_FILE));
        let reserved = match &path {
            Some(p) if p.exists() => {
                let text = std::fs::read_to_string(p).map_err(|e| io(p, e))?;
                // Written durably (whole or not at all): anything else is
                // outside damage, and guessing could reuse a version.
                text.trim().parse::<u64>().map_err(|_| LearnerError::checkpoint(p, format!("{:?} is not a version count (damaged: the versions this learner may use are unknown; delete the file to number from the checkpoint's again, and restart the actors with it)", text.trim())))?
            }
            _ => 0,
        };
        Ok(Versions { path, next: floor.max(reserved), reserved })
    }

    /// The next version (reserving a new block first when needed).
    pub fn take(&mut self) -> Result<u64> {
        let v = self.next;
        if v >= self.reserved {
            self.reserved = v + VERSION_BLOCK;
            if let Some(p) = &self.path {
                // Durable before any version of the block is used.
                proto::durable::write_atomic(p, format!("{}\n", self.reserved).as_bytes()).map_err(|e| io(p, e))?;
            }
        }
        self.next += 1;
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_grow_across_a_restart_that_lost_count() {
        let dir = std::env::temp_dir().join(format!("tcl-versions-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut v = Versions::open(Some(&dir), 1).unwrap();
        let first: Vec<u64> = (0..1500).map(|_| v.take().unwrap()).collect();
        assert_eq!((first[0], first[1499]), (1, 1500));
        // A crash: the restarted learner's checkpoint says version 40.
        let mut v = Versions::open(Some(&dir), 40).unwrap();
        assert!(v.take().unwrap() > 1500, "no version of the crashed learner is reused");
        // A checkpoint ahead of the reservation wins.
        let mut v = Versions::open(Some(&dir), 10_000).unwrap();
        assert_eq!(v.take().unwrap(), 10_000);
        std::fs::write(dir.join(VERSIONS_FILE), "x").unwrap();
        let e = Versions::open(Some(&dir), 1).err().unwrap();
        assert!(e.to_string().contains("is not a version count") && e.to_string().contains(VERSIONS_FILE), "{e}");
        let mut v = Versions::open(None, 7).unwrap();
        assert_eq!((v.take().unwrap(), v.take().unwrap()), (7, 8));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
