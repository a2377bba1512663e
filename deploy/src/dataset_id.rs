//! Which dataset an offline run trained on. A fresh launch records the
//! size and SHA-256 of its `replay.dataset` (a file, or a Minari
//! directory's file names and contents in path order) in
//! `runs/<run>/dataset.toml`, which a sweep keeps with the cell's curve; a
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
/// path order (links are not followed, so a loop cannot trap it).
fn files(path: &Path) -> Result<Vec<PathBuf>> {
    if !std::fs::symlink_metadata(path).with_context(|| format!("read {}", path.display()))?.is_dir() {
        return Ok(vec![path.to_owned()]);
    }
    let mut out = Vec::new();
    let mut dirs = vec![path.to_owned()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).with_context(|| format!("read {}", d.display()))? {
            let e = e.with_context(|| format!("read {}", d.display()))?;
            if e.file_type().with_context(|| format!("read {}", e.path().display()))?.is_dir() {
                dirs.push(e.path());
            } else {
                out.push(e.path());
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
        // A directory's file names are part of it, each with its length.
        let name = f.strip_prefix(path).unwrap_or(&f).to_string_lossy().into_owned();
        h.update((name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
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

/// Records `fp` in run directory (or kept cell) `dir`.
pub fn record(dir: &Path, fp: &Fingerprint) -> Result<()> {
    let text = toml::to_string(fp).context("dataset fingerprint as TOML")?;
    proto::durable::write_atomic(&dir.join(FILE), text.as_bytes()).with_context(|| format!("write {}", dir.join(FILE).display()))
}

/// What the first of `dirs` (the run, then its kept cell) that recorded a
/// fingerprint recorded (runs launched before fingerprints recorded none).
pub fn recorded(dirs: &[&Path]) -> Option<Fingerprint> {
    dirs.iter().find_map(|d| toml::from_str(&std::fs::read_to_string(d.join(FILE)).ok()?).ok())
}

/// Why a run recorded in `dirs` must run again: its dataset's contents
/// now (`now`, memoised by path: an error if the dataset cannot be read)
/// are not those it trained on.
pub fn changed(dirs: &[&Path], dataset: &str, now: &mut dyn FnMut(&str) -> Result<Fingerprint, String>) -> Result<Option<String>, String> {
    let Some(then) = recorded(dirs) else { return Ok(None) };
    let now = now(dataset)?;
    Ok((then != now).then(|| format!("the contents of replay.dataset ({then} when it ran, {now} now)")))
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
        let (run, cell) = (root.join("runs/r"), root.join("curves/c"));
        std::fs::create_dir_all(&run).unwrap();
        std::fs::create_dir_all(&cell).unwrap();
        record(&run, &of(file).unwrap()).unwrap();
        assert_eq!(recorded(&[&run, &cell]).unwrap(), of(file).unwrap());
        let mut fresh = |p: &str| of(p).map_err(|e| format!("{e:#}"));
        assert_eq!(changed(&[&run, &cell], file, &mut fresh), Ok(None), "the same dataset");
        // Collected again: same name and size, other bytes, and (like a
        // .tclr) ending in its own CRC-32, so the whole file's CRC is the same.
        let with_crc = |body: &[u8]| [body, &crc32fast::hash(body).to_le_bytes()].concat();
        std::fs::write(file, with_crc(b"transitions of one policy")).unwrap();
        record(&run, &of(file).unwrap()).unwrap();
        std::fs::write(file, with_crc(b"transitions of another p.")).unwrap();
        let why = changed(&[&run, &cell], file, &mut fresh).unwrap().expect("another dataset under the same name");
        assert!(why.contains("replay.dataset") && why.contains("when it ran"), "{why}");
        // The run's record comes first: a kept cell's copy from before a
        // rerun that has not finished does not hide the change.
        record(&cell, &of(file).unwrap()).unwrap();
        assert!(changed(&[&run, &cell], file, &mut fresh).unwrap().is_some());
        // Its run gone (a fresh clone), the kept copy speaks for it.
        assert_eq!(changed(&[&root.join("runs/gone"), &cell], file, &mut fresh), Ok(None));
        // A run that recorded nothing (launched before fingerprints) is not judged.
        assert_eq!(changed(&[&root.join("runs/old")], file, &mut fresh), Ok(None));
        // A dataset that cannot be read is an error, not "unchanged".
        assert!(changed(&[&run], root.join("gone.tclr").to_str().unwrap(), &mut fresh).is_err());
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
