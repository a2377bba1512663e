//! Minari datasets (HDF5 storage, Minari 0.5 layout): export of a store's
//! complete episodes and import into a store, for offline training.
//!
//! A dataset is a directory `<dir>/data/` holding `metadata.json` and
//! `main_data.hdf5`; put `<dir>` at `$MINARI_DATASETS_PATH/<dataset_id>` and
//! `minari.load_dataset(dataset_id)` opens it. In the HDF5 file, group
//! `episode_<i>` (attributes `id`, `total_steps`) holds `observations`
//! `[T+1, obs]` f32 (the final observation included), `actions` `[T, act]`
//! f32, `rewards` `[T]` f64, `terminations` and `truncations` `[T]` bool, and
//! `infos/policy_version` `[T+1]` i64 (the snapshot that acted; the last
//! entry belongs to the final observation). `metadata.json` carries the
//! dataset id, `minari_version`, `data_format = "hdf5"`, the observation and
//! action spaces (serialised gymnasium `Box`es), the totals, the algorithm
//! and a description.
//!
//! Only complete episodes are exported: from their first step to a
//! terminated or truncated step, with the final observation stored.
//! Imported episodes become one stream (actor 0, env 0) of a store, in id
//! order; one that does not fit the store's dims, or holds a non-finite
//! value (also after the cast to f32), is refused with the episode and
//! field named. The last step keeps TERMINATED when the dataset says
//! terminated (also when it says both), else it becomes TRUNCATED (an
//! episode a dataset ends is cut: its target bootstraps); a flag before the
//! last step is refused.

use crate::store::{Dims, SequenceStore};
use hdf5_metno as hdf5;
use proto::spec::EnvSpec;
use proto::wire::{flags, TransitionHeader};
use std::path::{Path, PathBuf};

/// The Minari format version written (read by every Minari 0.5 release).
pub const MINARI_VERSION: &str = "0.5.0";
const MAIN_FILE: &str = "main_data.hdf5";
const METADATA_FILE: &str = "metadata.json";

#[derive(Debug, thiserror::Error)]
pub enum MinariError {
    #[error("{path}: {err}")]
    Io { path: PathBuf, err: std::io::Error },
    #[error("{path}: HDF5 {what}: {msg}")]
    Hdf5 { path: PathBuf, what: String, msg: String },
    #[error("{path}: {what}")]
    Format { path: PathBuf, what: String },
    #[error("{path} already exists; remove it or choose another directory")]
    Exists { path: PathBuf },
    #[error("{path}: the dataset's observations have {got_obs} and actions {got_act} components; this store takes {want_obs} and {want_act}")]
    Dims { path: PathBuf, got_obs: usize, got_act: usize, want_obs: usize, want_act: usize },
    #[error("export to {path}: task {task} has obs {spec_obs} + action {spec_act}, but the buffer holds obs {obs} + action {act} (wrong --config?)")]
    SpecDims { path: PathBuf, task: String, spec_obs: usize, spec_act: usize, obs: usize, act: usize },
}

/// What to write into `metadata.json` besides the data.
#[derive(Debug, Clone)]
pub struct ExportMeta<'a> {
    /// Minari id, `(namespace/)name-v<version>`.
    pub dataset_id: &'a str,
    /// The env the data came from (spaces and bounds).
    pub spec: &'a EnvSpec,
    pub algorithm: &'a str,
    pub description: &'a str,
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    pub episodes: usize,
    pub steps: usize,
    /// Complete episodes left out because their final observation is not stored.
    pub without_final_obs: usize,
}

/// True for `(namespace/)name-v<version>` (Minari's dataset id syntax).
pub fn is_dataset_id(id: &str) -> bool {
    let Some((head, version)) = id.rsplit_once("-v") else { return false };
    let name_ok = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
    !version.is_empty() && version.chars().all(|c| c.is_ascii_digit()) && head.split('/').all(name_ok)
}

fn h5err(path: &Path, what: impl Into<String>) -> impl FnOnce(hdf5::Error) -> MinariError {
    let (path, what) = (path.to_owned(), what.into());
    move |e| MinariError::Hdf5 { path, what, msg: e.to_string() }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> MinariError {
    let path = path.to_owned();
    move |err| MinariError::Io { path, err }
}

/// A float as Python's `json` writes it (`Infinity` for an unbounded side).
fn py_json_float(x: f32) -> String {
    if x.is_infinite() {
        if x > 0.0 { "Infinity".into() } else { "-Infinity".into() }
    } else {
        format!("{}", x as f64)
    }
}

/// A gymnasium `Box` of f32 as Minari serialises it.
fn box_space(low: &[f32], high: &[f32]) -> String {
    let list = |v: &[f32]| v.iter().map(|x| py_json_float(*x)).collect::<Vec<_>>().join(", ");
    format!(
        "{{\"type\": \"Box\", \"dtype\": \"float32\", \"shape\": [{}], \"low\": [{}], \"high\": [{}]}}",
        low.len(),
        list(low),
        list(high)
    )
}

/// Per-component bounds of the spec's observation.
fn obs_bounds(spec: &EnvSpec) -> (Vec<f32>, Vec<f32>) {
    let mut low = Vec::new();
    let mut high = Vec::new();
    for f in &spec.obs {
        low.extend(std::iter::repeat_n(f.low, f.size));
        high.extend(std::iter::repeat_n(f.high, f.size));
    }
    (low, high)
}

/// Writes the store's complete episodes as a Minari dataset at `dir`
/// (created; it must not exist). Written to a temporary sibling first and
/// renamed into place, so `dir` is either whole or absent.
pub fn export(store: &SequenceStore, dir: &Path, meta: &ExportMeta<'_>) -> Result<ExportSummary, MinariError> {
    let d = store.dims();
    if meta.spec.obs_dim() != d.obs || meta.spec.action_dim != d.act {
        return Err(MinariError::SpecDims { path: dir.to_owned(), task: meta.spec.name.clone(), spec_obs: meta.spec.obs_dim(), spec_act: meta.spec.action_dim, obs: d.obs, act: d.act });
    }
    if !is_dataset_id(meta.dataset_id) {
        return Err(MinariError::Format { path: dir.to_owned(), what: format!("dataset id {:?} is not of the form (namespace/)name-v<version>", meta.dataset_id) });
    }
    if dir.exists() {
        return Err(MinariError::Exists { path: dir.to_owned() });
    }
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let data = tmp.join("data");
    std::fs::create_dir_all(&data).map_err(io_err(&data))?;
    let result = write_dataset(store, &data, meta);
    match result {
        Ok(summary) => {
            std::fs::rename(&tmp, dir).map_err(io_err(dir))?;
            Ok(summary)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(e)
        }
    }
}

fn write_dataset(store: &SequenceStore, data: &Path, meta: &ExportMeta<'_>) -> Result<ExportSummary, MinariError> {
    let d = store.dims();
    let path = data.join(MAIN_FILE);
    let file = hdf5::File::create(&path).map_err(h5err(&path, "create"))?;
    let mut summary = ExportSummary { episodes: 0, steps: 0, without_final_obs: 0 };
    for ep in store.episodes() {
        let Some(last) = ep.final_obs else {
            summary.without_final_obs += 1;
            continue;
        };
        let id = summary.episodes;
        let t = ep.steps.len();
        let name = format!("episode_{id}");
        let g = file.create_group(&name).map_err(h5err(&path, format!("group {name}")))?;
        let attr = |key: &str, v: i64| -> Result<(), MinariError> {
            g.new_attr::<i64>().create(key).and_then(|a| a.write_scalar(&v)).map_err(h5err(&path, format!("{name} attribute {key}")))
        };
        attr("id", id as i64)?;
        attr("total_steps", t as i64)?;
        let frames: Vec<usize> = ep.steps.iter().copied().chain([last]).collect();
        let obs: Vec<f32> = frames.iter().flat_map(|&s| store.obs_at(s).iter().copied()).collect();
        let act: Vec<f32> = ep.steps.iter().flat_map(|&s| store.action_at(s).iter().copied()).collect();
        let steps: Vec<(f32, u32, u64)> = ep.steps.iter().map(|&s| store.step_at(s)).collect();
        let rewards: Vec<f64> = steps.iter().map(|s| s.0 as f64).collect();
        let term: Vec<bool> = steps.iter().map(|s| s.1 & flags::TERMINATED != 0).collect();
        let trunc: Vec<bool> = steps.iter().map(|s| s.1 & flags::TRUNCATED != 0).collect();
        let versions: Vec<i64> = frames.iter().map(|&s| store.step_at(s).2 as i64).collect();
        let ds_err = |key: &str| h5err(&path, format!("{name}/{key}"));
        g.new_dataset::<f32>().shape((t + 1, d.obs)).create("observations").and_then(|x| x.write_raw(&obs)).map_err(ds_err("observations"))?;
        g.new_dataset::<f32>().shape((t, d.act)).create("actions").and_then(|x| x.write_raw(&act)).map_err(ds_err("actions"))?;
        g.new_dataset::<f64>().shape(t).create("rewards").and_then(|x| x.write_raw(&rewards)).map_err(ds_err("rewards"))?;
        g.new_dataset::<bool>().shape(t).create("terminations").and_then(|x| x.write_raw(&term)).map_err(ds_err("terminations"))?;
        g.new_dataset::<bool>().shape(t).create("truncations").and_then(|x| x.write_raw(&trunc)).map_err(ds_err("truncations"))?;
        let infos = g.create_group("infos").map_err(ds_err("infos"))?;
        infos.new_dataset::<i64>().shape(t + 1).create("policy_version").and_then(|x| x.write_raw(&versions)).map_err(ds_err("infos/policy_version"))?;
        summary.episodes += 1;
        summary.steps += t;
    }
    file.flush().map_err(h5err(&path, "flush"))?;
    drop(file);
    let size_mb = std::fs::metadata(&path).map_err(io_err(&path))?.len() as f64 / 1e6;
    let (low, high) = obs_bounds(meta.spec);
    let metadata = serde_json::json!({
        "dataset_id": meta.dataset_id,
        "minari_version": MINARI_VERSION,
        "data_format": "hdf5",
        "jpeg_encoding": false,
        "observation_space": box_space(&low, &high),
        "action_space": box_space(&meta.spec.action_low, &meta.spec.action_high),
        "total_episodes": summary.episodes,
        "total_steps": summary.steps,
        "dataset_size": (size_mb * 100.0).round() / 100.0,
        "algorithm_name": meta.algorithm,
        "author": ["TCL-RL"],
        "description": meta.description,
        "requirements": [],
    });
    let mpath = data.join(METADATA_FILE);
    let text = serde_json::to_string_pretty(&metadata).expect("metadata is plain JSON");
    std::fs::write(&mpath, text).map_err(io_err(&mpath))?;
    Ok(summary)
}

/// The dataset directory `path` names: `path` itself when it holds
/// `data/metadata.json`, its parent when it is that `data` folder.
pub fn dataset_root(path: &Path) -> Option<PathBuf> {
    if path.join("data").join(METADATA_FILE).is_file() {
        Some(path.to_owned())
    } else if path.file_name().is_some_and(|n| n == "data") && path.join(METADATA_FILE).is_file() {
        path.parent().map(Path::to_owned)
    } else {
        None
    }
}

/// True when `path` is a Minari dataset directory or its `data` folder.
pub fn is_minari_dir(path: &Path) -> bool {
    dataset_root(path).is_some()
}

/// What `metadata.json` says, as far as importing needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetInfo {
    pub dataset_id: String,
    pub total_episodes: usize,
    pub total_steps: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub algorithm: String,
    pub description: String,
}

/// The shape of a serialised 1-D `Box` space.
fn box_dim(path: &Path, key: &str, text: &str) -> Result<usize, MinariError> {
    let bad = |why: String| MinariError::Format { path: path.to_owned(), what: format!("{key}: {why}") };
    // Python's json writes unbounded sides as +-Infinity; only the shape matters here.
    let text = text.replace("-Infinity", "-1e300").replace("Infinity", "1e300").replace("NaN", "0");
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(format!("not a serialised space ({e})")))?;
    if v["type"] != "Box" {
        return Err(bad(format!("a {} space; only Box spaces of floats can be imported", v["type"])));
    }
    match v["shape"].as_array().map(|s| s.iter().map(|x| x.as_u64()).collect::<Vec<_>>()) {
        Some(s) if s.len() == 1 && s[0].is_some() => Ok(s[0].unwrap() as usize),
        _ => Err(bad(format!("shape {} is not 1-D", v["shape"]))),
    }
}

/// Reads `<dir>/data/metadata.json`.
pub fn info(dir: &Path) -> Result<DatasetInfo, MinariError> {
    let dir = dataset_root(dir).unwrap_or_else(|| dir.to_owned());
    let mpath = dir.join("data").join(METADATA_FILE);
    let text = std::fs::read_to_string(&mpath).map_err(io_err(&mpath))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| MinariError::Format { path: mpath.clone(), what: format!("not JSON: {e}") })?;
    let bad = |what: &str| MinariError::Format { path: mpath.clone(), what: what.to_string() };
    if v["data_format"].as_str().unwrap_or("hdf5") != "hdf5" {
        return Err(bad(&format!("data_format {} is not hdf5", v["data_format"])));
    }
    let space = |key: &str| -> Result<usize, MinariError> {
        let s = v[key].as_str().ok_or_else(|| bad(&format!("{key} missing (a dataset without spaces needs its gymnasium env)")))?;
        box_dim(&mpath, key, s)
    };
    Ok(DatasetInfo {
        dataset_id: v["dataset_id"].as_str().unwrap_or("").to_string(),
        total_episodes: v["total_episodes"].as_u64().ok_or_else(|| bad("total_episodes missing"))? as usize,
        total_steps: v["total_steps"].as_u64().ok_or_else(|| bad("total_steps missing"))? as usize,
        obs_dim: space("observation_space")?,
        act_dim: space("action_space")?,
        algorithm: v["algorithm_name"].as_str().unwrap_or("").to_string(),
        description: v["description"].as_str().unwrap_or("").to_string(),
    })
}

/// Steps one episode may have (a bound on what a file can make the
/// importer allocate before its data is read).
const MAX_EPISODE_STEPS: usize = 100_000_000;

/// The shape of dataset `key` of group `g` (metadata only, nothing read).
fn shape_of(g: &hdf5::Group, path: &Path, ep: &str, key: &str) -> Result<Vec<usize>, MinariError> {
    Ok(g.dataset(key).map_err(h5err(path, format!("{ep}/{key}")))?.shape())
}

/// Reads dataset `key` of group `g` as f64 values, after checking that its
/// shape is `want` (so a wrong or hostile shape is refused before it is
/// read).
fn read_f64(g: &hdf5::Group, path: &Path, ep: &str, key: &str, want: &[usize]) -> Result<Vec<f64>, MinariError> {
    let ds = g.dataset(key).map_err(h5err(path, format!("{ep}/{key}")))?;
    if ds.shape() != want {
        return Err(MinariError::Format { path: path.to_owned(), what: format!("{ep}/{key}: shape {:?}, expected {want:?}", ds.shape()) });
    }
    let v: Vec<f64> = ds.read_raw().map_err(h5err(path, format!("read {ep}/{key}")))?;
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(MinariError::Format { path: path.to_owned(), what: format!("{ep}/{key}: value {i} is {}", v[i]) });
    }
    Ok(v)
}

/// Frames the episodes of a Minari dataset hold (steps plus one final
/// observation each), counted from the HDF5 shapes (metadata only), so a
/// store can be sized by what the file holds rather than by what
/// `metadata.json` claims.
pub fn stored_frames(dir: &Path) -> Result<usize, MinariError> {
    let dir = &dataset_root(dir).unwrap_or_else(|| dir.to_owned());
    let info = info(dir)?;
    let path = dir.join("data").join(MAIN_FILE);
    let file = hdf5::File::open(&path).map_err(h5err(&path, "open"))?;
    let mut frames = 0usize;
    for e in 0..info.total_episodes {
        let ep = format!("episode_{e}");
        let g = file.group(&ep).map_err(h5err(&path, format!("group {ep} (metadata says {} episodes)", info.total_episodes)))?;
        let t = match shape_of(&g, &path, &ep, "rewards")?.as_slice() {
            [t] if *t <= MAX_EPISODE_STEPS => *t,
            s => return Err(MinariError::Format { path: path.clone(), what: format!("{ep}/rewards: shape {s:?}") }),
        };
        frames += t + 1;
    }
    Ok(frames)
}

/// Loads a Minari dataset into a new store of `capacity` transitions
/// (episode frames beyond it evict the oldest, as in a run).
pub fn import(dir: &Path, dims: Dims, capacity: usize) -> Result<(SequenceStore, DatasetInfo), MinariError> {
    let dir = &dataset_root(dir).unwrap_or_else(|| dir.to_owned());
    let info = info(dir)?;
    let path = dir.join("data").join(MAIN_FILE);
    if info.obs_dim != dims.obs || info.act_dim != dims.act {
        return Err(MinariError::Dims { path, got_obs: info.obs_dim, got_act: info.act_dim, want_obs: dims.obs, want_act: dims.act });
    }
    let file = hdf5::File::open(&path).map_err(h5err(&path, "open"))?;
    let mut store = SequenceStore::new(capacity, dims);
    let bad = |what: String| MinariError::Format { path: path.clone(), what };
    for e in 0..info.total_episodes {
        let ep = format!("episode_{e}");
        let g = file.group(&ep).map_err(h5err(&path, format!("group {ep} (metadata says {} episodes)", info.total_episodes)))?;
        // Every shape first (metadata only): an episode of T steps.
        let shapes = ["observations", "actions", "rewards", "terminations", "truncations"]
            .map(|k| shape_of(&g, &path, &ep, k));
        let [so, sa, sr, ste, stu] = shapes;
        let (so, sa, sr, ste, stu) = (so?, sa?, sr?, ste?, stu?);
        let t = match sr.as_slice() {
            [t] if (1..=MAX_EPISODE_STEPS).contains(t) => *t,
            _ => 0,
        };
        if t == 0 || so != [t + 1, dims.obs] || sa != [t, dims.act] || ste != [t] || stu != [t] {
            return Err(bad(format!(
                "{ep}: observations {so:?}, actions {sa:?}, rewards {sr:?}, terminations {ste:?}, truncations {stu:?} do not make an episode of T steps (1 to {MAX_EPISODE_STEPS}) with {} + {} dims",
                dims.obs, dims.act
            )));
        }
        let obs = read_f64(&g, &path, &ep, "observations", &so)?;
        let act = read_f64(&g, &path, &ep, "actions", &sa)?;
        let rew = read_f64(&g, &path, &ep, "rewards", &sr)?;
        let flag = |key: &str| -> Result<Vec<bool>, MinariError> {
            g.dataset(key).and_then(|d| d.read_raw::<bool>()).map_err(h5err(&path, format!("{ep}/{key}")))
        };
        let (term, trunc) = (flag("terminations")?, flag("truncations")?);
        if term.len() != t || trunc.len() != t {
            return Err(bad(format!("{ep}: {} terminations and {} truncations for {t} steps", term.len(), trunc.len())));
        }
        if let Some(i) = (0..t - 1).find(|&i| term[i] || trunc[i]) {
            return Err(bad(format!("{ep}: ends at step {i} of {t}")));
        }
        let versions: Vec<i64> = g.dataset("infos/policy_version").and_then(|d| d.read_raw()).unwrap_or_default();
        let version = |i: usize| versions.get(i).copied().unwrap_or(0).max(0) as u64;
        let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        let act32: Vec<f32> = act.iter().map(|&x| x as f32).collect();
        for (key, v) in [("observations", &obs32), ("actions", &act32)] {
            if let Some((i, x)) = proto::wire::first_non_finite(v) {
                return Err(bad(format!("{ep}/{key}: value {i} overflows f32 ({x})")));
            }
        }
        if let Some(i) = rew.iter().position(|r| !(*r as f32).is_finite()) {
            return Err(bad(format!("{ep}/rewards: value {i} overflows f32 ({})", rew[i])));
        }
        let zeros = vec![0.0; dims.act];
        for i in 0..=t {
            let mut f = if i == 0 { flags::FIRST } else { 0 };
            if i + 1 == t {
                // An episode a dataset ends without either flag was cut: bootstrap.
                f |= if term[i] { flags::TERMINATED } else { flags::TRUNCATED };
            }
            let (a, r) = if i == t { (&zeros[..], 0.0) } else { (&act32[i * dims.act..(i + 1) * dims.act], rew[i] as f32) };
            if i == t {
                f = flags::FINAL_OBS;
            }
            let h = TransitionHeader { episode: e as u64, step: i as u64, policy_version: version(i), sender: 1, flags: f, reward: r, ..Default::default() };
            store.insert(&h, &obs32[i * dims.obs..(i + 1) * dims.obs], a);
        }
    }
    Ok((store, info))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::{header, obs_of};
    use proto::spec::ObsField;

    fn spec() -> EnvSpec {
        EnvSpec {
            name: "test".into(),
            obs: vec![ObsField::new("a", 2, -1.0, 1.0), ObsField::new("b", 1, f32::NEG_INFINITY, f32::INFINITY)],
            action_dim: 1,
            action_low: vec![-2.0],
            action_high: vec![2.0],
            max_episode_steps: 10,
            control_period_s: 0.05,
            info: vec![],
            privileged: vec![],
            init_state: vec![],
        }
    }

    /// Two streams interleaved: complete episodes, one cut off by the ring's
    /// end (in progress), one terminated.
    fn filled() -> SequenceStore {
        let mut s = SequenceStore::new(1000, Dims { obs: 3, act: 1 });
        for ep in 0..3u64 {
            for step in 0..=5u64 {
                for actor in 0..2u32 {
                    let mut h = header(actor, 0, ep, step, 5);
                    h.policy_version = ep * 10 + step;
                    if actor == 1 && ep == 1 && step == 4 {
                        h.flags = flags::TERMINATED;
                    }
                    s.insert(&h, &obs_of(actor, 0, ep, step), &[step as f32 / 10.0]);
                }
            }
        }
        // An episode still running: not exported.
        for step in 0..3 {
            s.insert(&header(0, 0, 3, step, 5), &obs_of(0, 0, 3, step), &[0.0]);
        }
        s
    }

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tcl-minari-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn dataset_ids_follow_minari_syntax() {
        for ok in ["pen-v0", "tcl/pendulum-p/td3-tcl-v12", "a_b.c-v1"] {
            assert!(is_dataset_id(ok), "{ok}");
        }
        for bad in ["pen", "pen-v", "pen-vx", "/pen-v0", "a//b-v0", "p en-v0"] {
            assert!(!is_dataset_id(bad), "{bad}");
        }
    }

    #[test]
    fn export_then_import_gives_back_every_complete_episode() {
        let s = filled();
        let dir = temp("round");
        let meta = ExportMeta { dataset_id: "tcl/test/round-v0", spec: &spec(), algorithm: "td3-tcl", description: "test" };
        let sum = export(&s, &dir, &meta).unwrap();
        assert_eq!(sum, ExportSummary { episodes: 6, steps: 6 * 5, without_final_obs: 0 });
        let text = std::fs::read_to_string(dir.join("data/metadata.json")).unwrap();
        assert!(text.contains("Infinity") && text.contains("\"total_episodes\": 6"), "{text}");
        let (back, info) = import(&dir, s.dims(), 1000).unwrap();
        assert_eq!((info.total_episodes, info.obs_dim, info.act_dim), (6, 3, 1));
        let (a, b) = (s.episodes(), back.episodes());
        assert_eq!(b.len(), 6);
        // Same episodes in the same order (oldest first by their first step).
        for (ea, eb) in a.iter().zip(&b) {
            assert_eq!(ea.steps.len(), eb.steps.len());
            for (&x, &y) in ea.steps.iter().zip(&eb.steps) {
                assert_eq!(s.obs_at(x), back.obs_at(y));
                assert_eq!(s.action_at(x), back.action_at(y));
                assert_eq!(s.step_at(x), back.step_at(y), "reward, flags, version");
            }
            assert_eq!(s.obs_at(ea.final_obs.unwrap()), back.obs_at(eb.final_obs.unwrap()));
        }
        assert_eq!(s.episode_returns(), back.episode_returns());
        // A second export to the same place is refused, the first left intact.
        assert!(matches!(export(&s, &dir, &meta), Err(MinariError::Exists { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_datasets_are_refused_with_what_and_where() {
        let s = filled();
        let dir = temp("bad");
        let meta = ExportMeta { dataset_id: "bad-v0", spec: &spec(), algorithm: "td3", description: "" };
        export(&s, &dir, &meta).unwrap();
        let e = import(&dir, Dims { obs: 4, act: 1 }, 100).unwrap_err().to_string();
        assert!(e.contains("observations have 3") && e.contains("takes 4"), "{e}");
        // A metadata file that claims more episodes than the HDF5 file holds.
        let mpath = dir.join("data/metadata.json");
        let text = std::fs::read_to_string(&mpath).unwrap();
        std::fs::write(&mpath, text.replace("\"total_episodes\": 6", "\"total_episodes\": 7")).unwrap();
        let e = import(&dir, s.dims(), 1000).unwrap_err().to_string();
        assert!(e.contains("episode_6"), "{e}");
        // Steps claimed by metadata.json do not size anything.
        std::fs::write(&mpath, text.replace("\"total_steps\": ", "\"total_steps\": 1000000000000")).unwrap();
        let frames = stored_frames(&dir).unwrap();
        assert_eq!(frames, import(&dir, s.dims(), 100_000).unwrap().0.len());
        std::fs::write(&mpath, "{").unwrap();
        assert!(import(&dir, s.dims(), 1000).unwrap_err().to_string().contains("not JSON"));
        std::fs::write(&mpath, &text).unwrap();
        // An episode whose actions are of another shape: refused from the
        // shapes alone, naming the episode (nothing of it read).
        {
            let f = hdf5::File::open_rw(dir.join("data/main_data.hdf5")).unwrap();
            let g = f.group("episode_2").unwrap();
            g.unlink("actions").unwrap();
            g.new_dataset::<f64>().shape((3, 5)).create("actions").unwrap();
        }
        let e = import(&dir, s.dims(), 1000).unwrap_err().to_string();
        assert!(e.contains("episode_2") && e.contains("actions [3, 5]") && e.contains("do not make an episode"), "{e}");
        // Corrupt HDF5.
        std::fs::write(&mpath, text).unwrap();
        std::fs::write(dir.join("data/main_data.hdf5"), b"not hdf5").unwrap();
        let e = import(&dir, s.dims(), 1000).unwrap_err().to_string();
        assert!(e.contains("main_data.hdf5") && e.contains("open"), "{e}");
        // A bad id or wrong dims never leave a directory behind.
        let other = temp("bad-id");
        assert!(export(&s, &other, &ExportMeta { dataset_id: "no version", ..meta.clone() }).is_err());
        assert!(!other.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
