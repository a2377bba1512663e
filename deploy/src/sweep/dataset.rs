//! Which dataset an offline cell trained on. A cell records, when it starts
//! afresh, the size and SHA-256 of its `replay.dataset` (a file, or a
//! Minari directory's file names and contents in path order) in `curves/<cell>/dataset.toml`; a
//! later sweep that finds other contents under the same path runs the cell
//! again, so one figure never mixes runs of two datasets (a dataset
//! collected again from another policy keeps its name).

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::io::Read;
use std::path::{Path, PathBuf};

/// The recorded file in a kept cell.
pub const FILE: &str = "dataset.toml";

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fingerprint {
    /// `replay.dataset` as the config names it.
    pub path: String,
    pub bytes: u64,
    /// Lowercase hex. (Not a CRC: a file that ends in its own CRC-32, as a
    /// `.tclr` does, has the same CRC-32 whatever it holds.)
    pub sha256: String,
}

impl std::fmt::Display for Fingerprint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} bytes, SHA-256 {}", self.bytes, &self.sha256[..self.sha256.len().min(12)])
    }
}

/// The files of a dataset: itself, or every file under a directory, in
/// path order.
fn files(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.is_dir() {
        return Ok(vec![path.to_owned()]);
    }
    let mut out = Vec::new();
    let mut dirs = vec![path.to_owned()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).with_context(|| format!("read {}", d.display()))? {
            let p = e?.path();
            if p.is_dir() {
                dirs.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The fingerprint of the dataset at `path` (as the config names it).
pub fn of(path: &str) -> Result<Fingerprint> {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    let mut bytes = 0;
    let mut buf = vec![0u8; 1 << 20];
    for f in files(Path::new(path))? {
        // A directory's file names are part of it.
        h.update(f.strip_prefix(path).unwrap_or(&f).to_string_lossy().as_bytes());
        let mut r = std::fs::File::open(&f).with_context(|| format!("open {}", f.display()))?;
        loop {
            let n = r.read(&mut buf).with_context(|| format!("read {}", f.display()))?;
            if n == 0 {
                break;
            }
            h.update(&buf[..n]);
            bytes += n as u64;
        }
    }
    let sha256 = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    Ok(Fingerprint { path: path.to_string(), bytes, sha256 })
}

/// Records `fp` in kept cell `dir`.
pub fn record(dir: &Path, fp: &Fingerprint) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let text = toml::to_string(fp).context("dataset fingerprint as TOML")?;
    proto::durable::write_atomic(&dir.join(FILE), text.as_bytes()).with_context(|| format!("write {}", dir.join(FILE).display()))
}

/// What kept cell `dir` recorded, if it did (cells that ran before this
/// was recorded did not).
pub fn recorded(dir: &Path) -> Option<Fingerprint> {
    toml::from_str(&std::fs::read_to_string(dir.join(FILE)).ok()?).ok()
}

/// Why the cell kept in `dir` must run again: its dataset's contents are
/// not those it trained on; `now` memoises fingerprints by path.
pub fn changed(dir: &Path, dataset: &str, now: &mut dyn FnMut(&str) -> Option<Fingerprint>) -> Option<String> {
    let then = recorded(dir)?;
    let now = now(dataset)?;
    (then != now).then(|| format!("the contents of replay.dataset ({then} when it ran, {now} now)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recollected_dataset_under_the_same_name_is_told_apart() {
        let root = std::env::temp_dir().join(format!("tcl-dataset-fp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(root.join("minari/data")).unwrap();
        let file = root.join("d.tclr");
        std::fs::write(&file, b"transitions of one policy").unwrap();
        let file = file.to_str().unwrap();
        let cell = root.join("curves/c");
        record(&cell, &of(file).unwrap()).unwrap();
        assert_eq!(recorded(&cell).unwrap(), of(file).unwrap());
        let mut fresh = |p: &str| of(p).ok();
        assert_eq!(changed(&cell, file, &mut fresh), None, "the same dataset");
        // Collected again: same name and size, other bytes, and (like a
        // .tclr) ending in its own CRC-32, so the whole file's CRC is the same.
        let with_crc = |body: &[u8]| [body, &crc32fast::hash(body).to_le_bytes()].concat();
        std::fs::write(file, with_crc(b"transitions of one policy")).unwrap();
        record(&cell, &of(file).unwrap()).unwrap();
        std::fs::write(file, with_crc(b"transitions of another p.")).unwrap();
        let why = changed(&cell, file, &mut fresh).expect("another dataset under the same name");
        assert!(why.contains("replay.dataset") && why.contains("when it ran"), "{why}");
        // A cell that recorded nothing (it ran before fingerprints) is not judged.
        assert_eq!(changed(&root.join("curves/old"), file, &mut fresh), None);
        // A Minari directory: its files and their names count.
        let dir = root.join("minari");
        std::fs::write(dir.join("data/main_data.hdf5"), b"abc").unwrap();
        std::fs::write(dir.join("metadata.json"), b"{}").unwrap();
        let a = of(dir.to_str().unwrap()).unwrap();
        assert_eq!(a.bytes, 5);
        std::fs::rename(dir.join("metadata.json"), dir.join("other.json")).unwrap();
        assert_ne!(of(dir.to_str().unwrap()).unwrap().sha256, a.sha256, "a renamed file is another dataset");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
