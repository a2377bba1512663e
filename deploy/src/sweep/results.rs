//! A sweep's results: `results.csv` (a row per finished cell: its
//! overrides, env steps, wall clock, final evaluation and the first env
//! step at each of the task's target returns; an offline cell's steps are
//! its learner updates) and `results.md` (mean ± std
//! over seeds per task, algorithm and variant), and the rows a clone
//! without the runs reads back from `results.csv`.

use super::{Cell, Spec};
use crate::eval::FinalEval;
use crate::rundir::RunDir;
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::Path;

/// The overrides a cell's row names: the spec's and its variant's.
pub(super) fn overrides(spec: &Spec, cell: &Cell) -> String {
    let mut sets: Vec<String> = spec.set.clone();
    sets.extend(spec.variants.get(&cell.variant).cloned().unwrap_or_default());
    sets.join(" ")
}

/// A CSV field in double quotes, its own quotes doubled (RFC 4180).
fn csv_quoted(field: &str) -> String {
    format!("\"{}\"", field.replace('"', "\"\""))
}

/// The fields of one CSV line (double-quoted fields may hold commas and
/// doubled quotes).
fn csv_fields(line: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(ch) = chars.next() {
        match ch {
            '"' if quoted && chars.peek() == Some(&'"') => {
                chars.next();
                out.last_mut().expect("one field").push('"');
            }
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(String::new()),
            c => out.last_mut().expect("one field").push(c),
        }
    }
    out
}

/// The rows of an earlier `results.csv`, by cell: a sweep directory
/// committed without its runs (they are not kept in git) still knows what
/// finished. A row counts for a cell only if it names the same overrides;
/// a line that does not parse is skipped (the cell then runs again).
pub(super) fn recorded(dir: &Path) -> BTreeMap<(String, String, String, u64), Recorded> {
    let text = std::fs::read_to_string(dir.join("results.csv")).unwrap_or_default();
    text.lines().skip(1).filter_map(|l| Recorded::parse(&csv_fields(l))).collect()
}

/// One finished cell as `results.csv` holds it.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Recorded {
    pub(super) overrides: String,
    pub(super) figures: Figures,
}

impl Recorded {
    fn parse(f: &[String]) -> Option<((String, String, String, u64), Recorded)> {
        let [task, algo, variant, seed, overrides, steps, wall, mean, std, success, first] = f else { return None };
        let first = first
            .split(' ')
            .filter(|s| !s.is_empty())
            .map(|item| {
                let (label, at) = item.rsplit_once(':')?;
                let label = targets(task).iter().find(|t| t.0 == label)?.0;
                if at == "-" {
                    return Some((label, None));
                }
                let (steps, wall) = at.strip_suffix('s')?.split_once('@')?;
                Some((label, Some(Reached { steps: steps.parse().ok()?, wall_s: wall.parse().ok()? })))
            })
            .collect::<Option<Vec<_>>>()?;
        if first.len() != targets(task).len() {
            return None;
        }
        let figures = Figures { env_steps: steps.parse().ok()?, wall_s: wall.parse().ok()?, mean: mean.parse().ok()?, std: std.parse().ok()?, success: success.parse().ok()?, first };
        Some(((task.clone(), algo.clone(), variant.clone(), seed.parse().ok()?), Recorded { overrides: overrides.clone(), figures }))
    }
}

/// The targets a task's results report the first env step of: (column, eval.csv column, threshold).
fn targets(task: &str) -> &'static [(&'static str, usize, f64)] {
    // eval.csv: time_s,env_steps,version,mean_return,std_return,success,episodes
    match task {
        "pendulum-p" | "pendulum" => &[("return>=-200", 3, -200.0), ("return>=-150", 3, -150.0)],
        "lunar-lander-p" | "lunar-lander" => &[("return>=0", 3, 0.0), ("return>=100", 3, 100.0), ("return>=200", 3, 200.0)],
        "pen-touch" | "pen" | "pick-screwdriver-touch" | "hook-pull-tab-touch" => &[("success>=10%", 5, 0.1), ("success>=50%", 5, 0.5)],
        _ => &[],
    }
}

/// When a target was first reached: env steps and the run's wall clock then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Reached {
    steps: u64,
    wall_s: f64,
}

impl std::fmt::Display for Reached {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({:.0} s)", self.steps, self.wall_s)
    }
}

fn show(r: Option<Reached>) -> String {
    r.map(|r| r.to_string()).unwrap_or_else(|| "-".into())
}

/// The first evaluation at which each target was reached, from eval.csv.
fn first_at(run: &Path, task: &str) -> Vec<(&'static str, Option<Reached>)> {
    let text = std::fs::read_to_string(run.join("eval.csv")).unwrap_or_default();
    let rows: Vec<Vec<f64>> = text.lines().skip(1).filter_map(|l| l.split(',').map(|c| c.parse().ok()).collect()).collect();
    targets(task)
        .iter()
        .map(|&(label, col, thr)| {
            let hit = rows.iter().find(|r| r.get(col).is_some_and(|v| *v >= thr));
            (label, hit.map(|r| Reached { steps: r[1] as u64, wall_s: r[0] }))
        })
        .collect()
}

/// A finished cell's figures.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Figures {
    pub(super) env_steps: u64,
    pub(super) wall_s: f64,
    pub(super) mean: f64,
    pub(super) std: f64,
    pub(super) success: f64,
    pub(super) first: Vec<(&'static str, Option<Reached>)>,
}

/// A finished cell's row.
pub(super) struct Row {
    /// The cell's place in the grid (rows are written in grid order).
    pub(super) index: usize,
    pub(super) cell: Cell,
    pub(super) figures: Figures,
}

pub(super) fn row(index: usize, cell: &Cell, run: &Path) -> Result<Row> {
    let d = RunDir { root: run.to_owned() };
    let progress = d.load_progress()?;
    let eval: FinalEval = toml::from_str(&std::fs::read_to_string(d.final_eval()).with_context(|| format!("read {}", d.final_eval().display()))?)
        .with_context(|| format!("parse {}", d.final_eval().display()))?;
    // An offline cell's budget is its learner updates (it has no env steps).
    let steps = crate::budget::Budget::of_config(&d.load_config()?).pick(progress.env_steps, progress.updates);
    let figures = Figures { env_steps: steps, wall_s: progress.wall_s, mean: eval.mean, std: eval.std, success: eval.success, first: first_at(run, &cell.task) };
    Ok(Row { index, cell: cell.clone(), figures })
}

pub(super) fn write_results(dir: &Path, spec: &Spec, rows: &mut [Row]) -> Result<()> {
    rows.sort_by_key(|r| r.index);
    let rows: &[Row] = rows;
    let mut csv = String::from("task,algo,variant,seed,overrides,env_steps,wall_s,final_return_mean,final_return_std,final_success,first_env_step_at\n");
    for r in rows {
        let (c, f) = (&r.cell, &r.figures);
        let first: Vec<String> = f.first.iter().map(|(l, s)| format!("{l}:{}", s.map(|s| format!("{}@{:.1}s", s.steps, s.wall_s)).unwrap_or_else(|| "-".into()))).collect();
        csv.push_str(&format!(
            "{},{},{},{},{},{},{:.1},{:.3},{:.3},{:.4},\"{}\"\n",
            c.task,
            c.algo,
            c.variant,
            c.seed,
            csv_quoted(&overrides(spec, c)),
            f.env_steps,
            f.wall_s,
            f.mean,
            f.std,
            f.success,
            first.join(" ")
        ));
    }
    std::fs::write(dir.join("results.csv"), csv).with_context(|| format!("write {}", dir.join("results.csv").display()))?;
    let mut groups: BTreeMap<(String, String, String), Vec<&Row>> = BTreeMap::new();
    for r in rows {
        groups.entry((r.cell.task.clone(), r.cell.algo.clone(), r.cell.variant.clone())).or_default().push(r);
    }
    let mut md = format!("# Sweep {}\n\nFinal evaluation (10 episodes at the end of each run): mean ± std over seeds of the runs' means. Steps are env steps; an offline cell's (no actors) are learner updates.\n\n", spec.name);
    md.push_str("| task | algo | variant | seeds | env steps | final return | final success | first env step (wall clock) at target, per seed |\n|---|---|---|---|---|---|---|---|\n");
    for ((task, algo, variant), rs) in &groups {
        let n = rs.len() as f64;
        let mean = rs.iter().map(|r| r.figures.mean).sum::<f64>() / n;
        let std = (rs.iter().map(|r| (r.figures.mean - mean).powi(2)).sum::<f64>() / n).sqrt();
        let success = rs.iter().map(|r| r.figures.success).sum::<f64>() / n;
        let steps = rs.iter().map(|r| r.figures.env_steps).max().unwrap_or(0);
        let firsts: Vec<String> = targets(task)
            .iter()
            .enumerate()
            .map(|(i, (label, _, _))| {
                let per: Vec<String> = rs.iter().map(|r| show(r.figures.first[i].1)).collect();
                format!("{label}: {}", per.join(", "))
            })
            .collect();
        md.push_str(&format!("| {task} | {algo} | {} | {} | {steps} | {mean:.1} ± {std:.1} | {:.0}% | {} |\n", if variant.is_empty() { "-" } else { variant }, rs.len(), 100.0 * success, firsts.join("; ")));
    }
    std::fs::write(dir.join("results.md"), md).with_context(|| format!("write {}", dir.join("results.md").display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::Config;
    use std::path::PathBuf;

    #[test]
    fn results_csv_records_finished_cells_for_a_sweep_without_its_runs() {
        let dir = std::env::temp_dir().join(format!("tcl-sweep-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let spec = Spec {
            name: "s".into(),
            configs: [("lunar-lander-p".to_string(), PathBuf::from("unused"))].into(),
            algos: vec!["td3-tcl".into()],
            seeds: vec![0, 1],
            set: vec!["actor.total_env_steps=100".into(), "learner.hidden=[1,2]".into(), "run.name=\"a,b\"".into()],
            variants: [("v".to_string(), vec!["replay.burn_in=8".to_string()])].into(),
        };
        let cell = |seed| Cell { task: "lunar-lander-p".into(), algo: "td3-tcl".into(), variant: "v".into(), seed, name: format!("c{seed}"), config: Config::default() };
        let first = vec![("return>=0", Some(Reached { steps: 4000, wall_s: 12.5 })), ("return>=100", None), ("return>=200", None)];
        let figures = Figures { env_steps: 100, wall_s: 33.2, mean: -91.25, std: 4.5, success: 0.25, first };
        let mut rows = vec![Row { index: 0, cell: cell(0), figures: figures.clone() }, Row { index: 1, cell: cell(1), figures: figures.clone() }];
        write_results(&dir, &spec, &mut rows).unwrap();
        // Seed 1's row was written with other overrides: it must not count.
        let text = std::fs::read_to_string(dir.join("results.csv")).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let changed = format!("{}\n{}\n{}\ngarbage,line\n", lines[0], lines[1], lines[2].replace("burn_in=8", "burn_in=16"));
        std::fs::write(dir.join("results.csv"), changed).unwrap();
        let got = recorded(&dir);
        let key = |seed| ("lunar-lander-p".to_string(), "td3-tcl".to_string(), "v".to_string(), seed);
        let r0 = &got[&key(0)];
        assert_eq!(r0.figures, figures);
        assert_eq!(r0.overrides, overrides(&spec, &cell(0)));
        assert_ne!(got[&key(1)].overrides, overrides(&spec, &cell(1)), "another override set is another cell");
        assert_eq!(got.len(), 2, "an unreadable line is skipped");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
