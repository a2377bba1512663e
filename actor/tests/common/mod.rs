//! Helpers shared by the integration tests: running the Gymnasium
//! reference scripts when the project venv exists, and statistics.

#![allow(dead_code)]

use std::io::Write;

/// Runs `actor/py/<script>` on an input file holding `input`; `None` (and a
/// note on stderr) when the venv is not set up, so the test can skip.
pub fn python_reference(script: &str, input: &str) -> Option<String> {
    if actor::python::venv_python().is_none() {
        eprintln!("SKIPPED Gymnasium comparison: no venv at {}", actor::python::venv_dir().display());
        return None;
    }
    let mut file = tempfile(script);
    file.1.write_all(input.as_bytes()).unwrap();
    drop(file.1);
    let out = actor::python::run_script(script, &[file.0.to_str().unwrap()]).expect("reference script runs");
    std::fs::remove_file(&file.0).ok();
    Some(out)
}

/// Runs a reference script with arguments; `None` when there is no venv.
pub fn python_run(script: &str, args: &[&str]) -> Option<String> {
    if actor::python::venv_python().is_none() {
        eprintln!("SKIPPED Gymnasium comparison: no venv at {}", actor::python::venv_dir().display());
        return None;
    }
    Some(actor::python::run_script(script, args).expect("reference script runs"))
}

/// The env `made`, or `None` (with a note) when its assets are missing
/// because the project venv is not set up; any other error fails the test,
/// naming `what`.
pub fn or_skip<T>(what: &str, made: Result<T, actor::EnvError>) -> Option<T> {
    match made {
        Ok(env) => Some(env),
        Err(e @ actor::EnvError::Unavailable { .. }) if actor::python::venv_python().is_none() => {
            eprintln!("SKIPPED {what}: {e}");
            None
        }
        Err(e) => panic!("{what}: {e}"),
    }
}

fn tempfile(tag: &str) -> (std::path::PathBuf, std::fs::File) {
    let path = std::env::temp_dir().join(format!("tcl-actor-{}-{}-{}.txt", tag, std::process::id(), unique()));
    let file = std::fs::File::create(&path).unwrap();
    (path, file)
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

/// A fresh temporary directory for a test.
pub fn temp_dir(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("tcl-actor-{}-{}-{}", tag, std::process::id(), unique()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Mean, sample standard deviation and standard error of the mean.
pub fn stats(xs: &[f64]) -> (f64, f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt(), (var / n).sqrt())
}

/// Parses whitespace-separated numbers.
pub fn numbers(s: &str) -> Vec<f64> {
    s.split_whitespace().map(|v| v.parse().unwrap()).collect()
}

/// Two-sample Kolmogorov–Smirnov statistic: the largest gap between the
/// empirical distribution functions of `a` and `b`.
pub fn ks_statistic(a: &[f64], b: &[f64]) -> f64 {
    let mut a = a.to_vec();
    let mut b = b.to_vec();
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (mut i, mut j, mut d) = (0, 0, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / a.len() as f64 - j as f64 / b.len() as f64).abs());
    }
    d
}

/// The KS critical value at significance 0.001 for samples of `n` and `m`
/// (asymptotic: 1.95 sqrt((n + m) / (n m)); conservative with ties).
pub fn ks_critical_001(n: usize, m: usize) -> f64 {
    1.95 * ((n + m) as f64 / (n as f64 * m as f64)).sqrt()
}
