//! `tcl plot RUN_DIR|SWEEP_DIR...`: learning curves (evaluation return
//! against env steps, an offline run's against learner updates) to PNG or
//! SVG, one panel per task. Runs whose
//! resolved configs agree but for the run section (name, seed, ids) and the
//! metrics ports are one group, drawn as their mean with a ±1 std band
//! across seeds (the paper's Fig. 4 style); each group's label is its
//! algorithm and the keys in which it differs from the task's other groups
//! of that algorithm.

use crate::budget::Budget;
use anyhow::{bail, Context, Result};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct PlotCmd {
    /// Run directories (from `tcl launch`) or sweep directories (`tcl sweep`: its finished cells).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output file, PNG or (by its `.svg` extension) SVG (default: curves.png
    /// in the first run or sweep directory).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Plot the training episode return (metrics.csv) instead of evaluation.
    #[arg(long)]
    train: bool,
}

/// (x, return) points of one run, x from column `x` (env_steps, or an
/// offline run's updates).
pub fn read_curve(run: &Path, train: bool, x: &str) -> Result<Vec<(f64, f64)>> {
    let (file, col) = if train { ("metrics.csv", "mean_return") } else { ("eval.csv", "mean_return") };
    let p = run.join(file);
    let text = std::fs::read_to_string(&p).with_context(|| format!("read {}", p.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    // A run from before offline evaluations were placed at updates has
    // only env_steps (its offline eval.csv then holds no rows).
    let x_at = header.iter().position(|h| *h == x).or_else(|| header.iter().position(|h| *h == "env_steps"));
    let (Some(xi), Some(yi)) = (x_at, header.iter().position(|h| *h == col)) else {
        bail!("{}: no {x} / {col} columns", p.display());
    };
    let mut pts = Vec::new();
    for (n, l) in lines.enumerate() {
        if l.starts_with("time_s") {
            continue; // a resumed run's repeated header
        }
        let c: Vec<&str> = l.split(',').collect();
        let (Some(x), Some(y)) = (c.get(xi).and_then(|v| v.parse::<f64>().ok()), c.get(yi).and_then(|v| v.parse::<f64>().ok())) else {
            bail!("{}:{}: malformed row `{l}`", p.display(), n + 2);
        };
        if y.is_finite() {
            pts.push((x, y));
        }
    }
    Ok(pts)
}

/// The keys that decide a run's group: every `section.key` of its resolved
/// config but the run section (name, seed, ids, directory) and the metrics ports.
fn config_key(cfg: &proto::Config) -> BTreeMap<String, String> {
    cfg.sections()
        .into_iter()
        .filter(|(section, _)| *section != "run" && *section != "metrics")
        .flat_map(|(section, fields)| fields.into_iter().map(move |f| (format!("{section}.{}", f.key), f.value)))
        .collect()
}

/// Names of the cells of the sweep directory's spec as it last ran; `None`
/// (every cell drawn, with a warning) where it does not parse.
fn spec_cells(sweep: &Path) -> Option<Vec<String>> {
    let path = sweep.join("spec.toml");
    let parsed = std::fs::read_to_string(&path).map_err(anyhow::Error::from).and_then(|t| Ok(toml::from_str::<crate::sweep::Spec>(&t)?));
    match parsed {
        Ok(spec) => Some(spec.cell_names()),
        Err(e) => {
            eprintln!("tcl plot: {}: {e:#}; drawing every run found there", path.display());
            None
        }
    }
}

/// Run directories of the arguments: a sweep directory stands for its
/// finished cells (as its results do: a stopped run would cut the mean
/// curve short), those of its spec only, each drawn once: from its kept
/// copy (`curves/<cell>/`, in git) where the sweep keeps one, else (a sweep
/// older than those) from its newest run; a run directory stands for
/// itself.
pub fn expand(paths: &[PathBuf]) -> Vec<PathBuf> {
    let finished = |r: &Path| std::fs::read_to_string(r.join("progress.toml")).is_ok_and(|t| t.lines().any(|l| l.trim() == "finished = true"));
    let mut out = Vec::new();
    for p in paths {
        if !p.join("spec.toml").exists() {
            out.push(p.clone());
            continue;
        }
        let kept = crate::kept::all(p);
        // Each cell's newest run (`<name>-<timestamp>` sorts by time).
        let mut newest: BTreeMap<String, PathBuf> = BTreeMap::new();
        let mut runs: Vec<PathBuf> = std::fs::read_dir(p.join("runs")).into_iter().flatten().flatten().map(|e| e.path()).collect();
        runs.sort();
        for r in runs {
            if let Ok(cfg) = crate::rundir::RunDir::open(&r).and_then(|d| d.load_config()) {
                newest.insert(cfg.run.name, r);
            }
        }
        let in_spec = spec_cells(p);
        let wanted = |name: &str| in_spec.as_ref().is_none_or(|names| names.iter().any(|n| n == name));
        let mut cells: Vec<PathBuf> =
            newest.into_iter().filter(|(name, _)| wanted(name) && !kept.iter().any(|(k, _)| k == name)).map(|(_, r)| r).collect();
        cells.extend(kept.into_iter().filter(|(name, _)| wanted(name)).map(|(_, d)| d));
        cells.retain(|r| finished(r));
        cells.sort();
        out.extend(cells);
    }
    out
}

/// One group of runs: a config without its seed.
struct Group {
    task: String,
    algo: String,
    key: BTreeMap<String, String>,
    budget: u64,
    /// What x counts (env steps; updates offline).
    unit: Budget,
    curves: Vec<Vec<(f64, f64)>>,
}

/// Groups runs by task and config key.
fn groups(runs: &[PathBuf], train: bool) -> Result<Vec<Group>> {
    let mut out: Vec<Group> = Vec::new();
    for r in runs {
        let cfg = crate::rundir::RunDir::open(r)?.load_config()?;
        let unit = Budget::of_config(&cfg);
        let c = read_curve(r, train, unit.column())?;
        if c.is_empty() {
            continue;
        }
        let key = config_key(&cfg);
        match out.iter_mut().find(|g| g.key == key) {
            Some(g) => g.curves.push(c),
            None => out.push(Group { task: cfg.env.task.to_string(), algo: cfg.learner.algo.to_string(), key, budget: unit.total(&cfg), unit, curves: vec![c] }),
        }
    }
    Ok(out)
}

/// Labels of a task's groups: the algorithm, and the keys in which the
/// group differs from the task's other groups of the same algorithm (each
/// algorithm has its own shipped config; their differences are not news).
fn labels(groups: &[&Group]) -> Vec<String> {
    groups
        .iter()
        .map(|g| {
            let diffs: Vec<String> = g
                .key
                .iter()
                .filter(|(k, v)| groups.iter().filter(|o| o.algo == g.algo).any(|o| o.key.get(*k) != Some(v)))
                .map(|(k, v)| format!("{}={v}", k.rsplit('.').next().unwrap_or(k)))
                .collect();
            if diffs.is_empty() { g.algo.clone() } else { format!("{} ({})", g.algo, diffs.join(", ")) }
        })
        .collect()
}

/// Decimals of the y ticks for a span of `span` (about 10 ticks): none
/// from 20 up, else enough that neighbouring ticks read differently.
fn tick_decimals(span: f64) -> usize {
    if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    }
}

/// Mean and std across curves on a common grid (linear interpolation,
/// within the range all curves cover).
pub fn mean_std(curves: &[Vec<(f64, f64)>], points: usize) -> Vec<(f64, f64, f64)> {
    let lo = curves.iter().filter_map(|c| c.first().map(|p| p.0)).fold(f64::MIN, f64::max);
    let hi = curves.iter().filter_map(|c| c.last().map(|p| p.0)).fold(f64::MAX, f64::min);
    if curves.is_empty() || hi.partial_cmp(&lo).is_none_or(|o| o.is_lt()) {
        return vec![];
    }
    let interp = |c: &[(f64, f64)], x: f64| {
        let i = c.partition_point(|p| p.0 < x);
        if i == 0 {
            return c[0].1;
        }
        if i >= c.len() {
            return c[c.len() - 1].1;
        }
        let (a, b) = (c[i - 1], c[i]);
        if b.0 == a.0 { b.1 } else { a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0) }
    };
    (0..points)
        .map(|k| {
            let x = if points == 1 { lo } else { lo + (hi - lo) * k as f64 / (points - 1) as f64 };
            let ys: Vec<f64> = curves.iter().map(|c| interp(c, x)).collect();
            let m = ys.iter().sum::<f64>() / ys.len() as f64;
            let s = (ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / ys.len() as f64).sqrt();
            (x, m, s)
        })
        .collect()
}

/// A curve to draw: its group's label, how many runs it averages, and its (x, mean, std) points.
type Series = (String, usize, Vec<(f64, f64, f64)>);

/// Draws the curves of `runs` into `out` (SVG when it ends in `.svg`).
pub fn plot(runs: &[PathBuf], out: &Path, train: bool) -> Result<()> {
    let groups = groups(runs, train)?;
    if groups.is_empty() {
        bail!("no data points in {} yet", if train { "metrics.csv" } else { "eval.csv" });
    }
    let mut tasks: Vec<String> = groups.iter().map(|g| g.task.clone()).collect();
    tasks.sort();
    tasks.dedup();
    let most = tasks.iter().map(|t| groups.iter().filter(|g| &g.task == t).count()).max().unwrap_or(0);
    let strip = legend_height(most);
    let size = (900 * tasks.len().min(2) as u32, (560 + strip) * tasks.len().div_ceil(2) as u32);
    crate::figure::save(out, size, |root| draw(root, &tasks, &groups, train, strip))
}

/// Pixels a legend row takes.
const LEGEND_ROW: u32 = 22;
/// Pixels around a chart, and of its y axis's labels: the legend's
/// entries start where the plotting area does.
const MARGIN: i32 = 12;
const Y_LABELS: i32 = 60;

/// Pixels of the legend strip under a panel of `entries` curves, two a row.
fn legend_height(entries: usize) -> u32 {
    LEGEND_ROW * entries.div_ceil(2) as u32 + 12
}

/// The legend of a panel in its own strip under the chart, two entries a
/// row, so it never hides a curve.
fn draw_legend(strip: &crate::figure::Area<'_>, entries: &[(String, RGBAColor)]) -> Result<()> {
    let (w, _) = strip.dim_in_pixel();
    let left = MARGIN + Y_LABELS;
    let col = (w as i32 - left - 8) / 2;
    for (i, (label, color)) in entries.iter().enumerate() {
        let (x, y) = (left + (i as i32 % 2) * col, 4 + (i as i32 / 2) * LEGEND_ROW as i32);
        strip.draw(&PathElement::new(vec![(x, y + 8), (x + 24, y + 8)], color.stroke_width(2))).map_err(|e| anyhow::anyhow!("{e}"))?;
        strip.draw(&Text::new(label.as_str(), (x + 32, y), ("sans-serif", 14))).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(())
}

fn draw(root: &crate::figure::Area<'_>, tasks: &[String], groups: &[Group], train: bool, strip: u32) -> Result<()> {
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let panels = root.split_evenly((tasks.len().div_ceil(2), tasks.len().min(2)));
    for (task, panel) in tasks.iter().zip(panels.iter()) {
        let (area, legend) = panel.split_vertically(panel.dim_in_pixel().1 - strip);
        let gs: Vec<&Group> = groups.iter().filter(|g| &g.task == task).collect();
        let names = labels(&gs);
        // (label, runs, points of (x, mean, std)).
        let series: Vec<Series> = gs
            .iter()
            .zip(names)
            .map(|(g, name)| {
                let pts = if g.curves.len() == 1 { g.curves[0].iter().map(|p| (p.0, p.1, 0.0)).collect() } else { mean_std(&g.curves, 200) };
                (name, g.curves.len(), pts)
            })
            .collect();
        let budget = gs.iter().map(|g| g.budget).max().unwrap_or(0);
        // A panel mixing online and offline runs has two units on one axis.
        let unit = if gs.iter().all(|g| g.unit == gs[0].unit) { gs[0].unit.unit() } else { "env steps or updates" };
        let x_max = series.iter().flat_map(|s| s.2.iter().map(|p| p.0)).fold(1.0f64, f64::max).max(budget as f64);
        let y_min = series.iter().flat_map(|s| s.2.iter().map(|p| p.1 - p.2)).fold(f64::MAX, f64::min);
        let y_max = series.iter().flat_map(|s| s.2.iter().map(|p| p.1 + p.2)).fold(f64::MIN, f64::max);
        let pad = ((y_max - y_min).abs() * 0.05).max(1.0);
        // Integer ticks, unless the curves span so little that they would repeat.
        let decimals = tick_decimals(y_max - y_min + 2.0 * pad);
        let what = if train { "training episode return" } else { "evaluation return" };
        let mut chart = ChartBuilder::on(&area)
            .caption(format!("{task}: {what}, {budget} {unit}"), ("sans-serif", 20))
            .margin(MARGIN as u32)
            .margin_right(36)
            .x_label_area_size(40)
            .y_label_area_size(Y_LABELS as u32)
            .build_cartesian_2d(0.0..x_max, (y_min - pad)..(y_max + pad))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc(unit)
            .y_desc("return")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.*}", decimals, y = y))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut entries = Vec::with_capacity(series.len());
        for (i, (name, n, pts)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            if *n > 1 {
                let band: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1 + p.2)).chain(pts.iter().rev().map(|p| (p.0, p.1 - p.2))).collect();
                chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.2).filled()))).map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            let label = if *n > 1 { format!("{name} (mean ± std, {n} seeds)") } else { name.clone() };
            chart.draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), color.stroke_width(2))).map_err(|e| anyhow::anyhow!("{e}"))?;
            entries.push((label, color));
        }
        draw_legend(&legend, &entries)?;
    }
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

impl PlotCmd {
    pub fn run(self) -> Result<()> {
        let out = self.out.clone().unwrap_or_else(|| self.runs[0].join(if self.train { "train.png" } else { "curves.png" }));
        plot(&expand(&self.runs), &out, self.train)?;
        println!("{}", out.display());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_stay_integer_unless_they_would_repeat() {
        assert_eq!(tick_decimals(1400.0), 0);
        assert_eq!(tick_decimals(20.0), 0);
        // A flat curve at 200 padded by 1 either side: ticks 0.2 apart.
        assert_eq!(tick_decimals(2.0), 1);
        assert_eq!(tick_decimals(0.5), 2);
    }

    #[test]
    fn mean_std_of_identical_curves_has_zero_spread() {
        let c = vec![(0.0, 1.0), (10.0, 3.0)];
        let m = mean_std(&[c.clone(), c], 3);
        assert_eq!(m, vec![(0.0, 1.0, 0.0), (5.0, 2.0, 0.0), (10.0, 3.0, 0.0)]);
    }

    #[test]
    fn mean_std_interpolates_and_spreads() {
        let a = vec![(0.0, 0.0), (10.0, 10.0)];
        let b = vec![(0.0, 2.0), (10.0, 12.0)];
        let m = mean_std(&[a, b], 2);
        assert_eq!(m[1], (10.0, 11.0, 1.0));
    }

    fn fake_run(dir: &Path, name: &str, set: &[&str]) -> PathBuf {
        let mut cfg = proto::Config::default();
        for o in set {
            cfg.apply_override(o).unwrap();
        }
        let root = dir.join(name);
        std::fs::create_dir_all(&root).unwrap();
        std::fs::write(root.join("config.toml"), cfg.to_documented_toml()).unwrap();
        std::fs::write(root.join("eval.csv"), "time_s,env_steps,version,mean_return,std_return,success,episodes\n1,100,1,-900,1,0,5\n2,200,2,-500,1,0,5\n").unwrap();
        root
    }

    #[test]
    fn a_sweep_directory_stands_for_its_finished_cells_kept_or_run() {
        let dir = std::env::temp_dir().join(format!("tcl-plot-sweep-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("runs")).unwrap();
        std::fs::write(dir.join("spec.toml"), "name = \"s\"\nalgos = [\"td3\"]\nseeds = [0, 1]\n[configs]\npendulum-p = \"x\"\n").unwrap();
        let run = |dir_name: &str, cell: &str, seed: u64, finished: bool| {
            let r = fake_run(&dir.join("runs"), dir_name, &[&format!("run.seed={seed}"), &format!("run.name=\"{cell}\"")]);
            std::fs::write(r.join("progress.toml"), format!("env_steps = 200\nfinished = {finished}\n")).unwrap();
            r
        };
        let (done_cell, again_cell) = ("pendulum-p-td3-seed0", "pendulum-p-td3-seed1");
        let done = run("pendulum-p-td3-seed0-20261221-000000", done_cell, 0, true);
        // The second seed: a finished run, then a rerun (its config changed) stopped half-way.
        let old = run("pendulum-p-td3-seed1-20261220-000000", again_cell, 1, true);
        let rerun = run("pendulum-p-td3-seed1-20261221-000000", again_cell, 1, false);
        // A finished run of a cell the spec no longer has.
        let dropped = run("pendulum-p-td3-seed2-20261221-000000", "pendulum-p-td3-seed2", 2, true);
        assert_eq!(expand(std::slice::from_ref(&dir)), vec![done.clone()], "each cell of the spec: its newest run, if finished");
        assert_eq!(expand(std::slice::from_ref(&old)), vec![old.clone()], "a run named itself is drawn");
        // Kept copies: a finished cell is drawn once, from its copy; a
        // stopped cell's copy is not drawn, nor its older run; a clone
        // without runs/ draws the copies.
        crate::kept::keep(&dir, done_cell, &done, crate::kept::Keep::Curve).unwrap();
        crate::kept::keep(&dir, again_cell, &rerun, crate::kept::Keep::Curve).unwrap();
        crate::kept::keep(&dir, "pendulum-p-td3-seed2", &dropped, crate::kept::Keep::Curve).unwrap();
        let kept_done = crate::kept::dir_of(&dir, done_cell);
        assert_eq!(expand(std::slice::from_ref(&dir)), vec![kept_done.clone()]);
        std::fs::remove_dir_all(dir.join("runs")).unwrap();
        assert_eq!(expand(std::slice::from_ref(&dir)), vec![kept_done.clone()]);
        assert_eq!(groups(std::slice::from_ref(&kept_done), false).unwrap()[0].curves, vec![vec![(100.0, -900.0), (200.0, -500.0)]]);
        // A spec that does not parse: every finished copy is drawn.
        std::fs::write(dir.join("spec.toml"), "algos = 3").unwrap();
        assert_eq!(expand(std::slice::from_ref(&dir)), vec![kept_done, crate::kept::dir_of(&dir, "pendulum-p-td3-seed2")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn runs_group_by_config_without_seed_and_are_labelled_by_their_differences() {
        let dir = std::env::temp_dir().join(format!("tcl-plot-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        // Same run name for all: the name must not decide the group.
        let runs = vec![
            fake_run(&dir, "a", &["run.seed=0"]),
            fake_run(&dir, "b", &["run.seed=1"]),
            fake_run(&dir, "c", &["learner.algo=td3-lstm"]),
            fake_run(&dir, "d", &["learner.critic_lr=0.01"]),
            fake_run(&dir, "e", &["env.task=lunar-lander-p"]),
        ];
        let g = groups(&runs, false).unwrap();
        let sizes: Vec<(String, usize)> = g.iter().map(|g| (g.task.clone(), g.curves.len())).collect();
        assert_eq!(sizes, [("pendulum-p".into(), 2), ("pendulum-p".into(), 1), ("pendulum-p".into(), 1), ("lunar-lander-p".into(), 1)]);
        let pend: Vec<&Group> = g.iter().filter(|g| g.task == "pendulum-p").collect();
        assert_eq!(labels(&pend), ["td3-tcl (critic_lr=0.0003)", "td3-lstm", "td3-tcl (critic_lr=0.01)"]);
        let out = dir.join("p.svg");
        plot(&runs, &out, false).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.contains("pendulum-p: evaluation return") && svg.contains("lunar-lander-p: evaluation return"), "one panel per task");
        // The legend lies under the x axis's title, off the curves.
        let axis = text_y(&svg, "env steps");
        for label in ["td3-tcl (critic_lr=0.0003) (mean ± std, 2 seeds)", "td3-lstm", "td3-tcl (critic_lr=0.01)"] {
            assert!(text_y(&svg, label) > axis, "{label}: legend at y {} above the axis title at {axis}", text_y(&svg, label));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The y of the first SVG text whose content is `content`.
    fn text_y(svg: &str, content: &str) -> f64 {
        let found = svg.split("<text").skip(1).find_map(|t| {
            let (attrs, rest) = t.split_once('>')?;
            (rest.split("</text>").next()?.trim() == content).then_some(attrs)
        });
        let attrs = found.unwrap_or_else(|| panic!("no text {content:?}"));
        let y = &attrs[attrs.find(" y=\"").expect("a y") + 4..];
        y[..y.find('"').unwrap()].parse().unwrap()
    }

    #[test]
    fn an_offline_run_is_drawn_against_its_updates() {
        let dir = std::env::temp_dir().join(format!("tcl-plot-offline-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let offline = ["replay.dataset=\"d.tclr\"", "learner.max_updates=3000", "learner.algo=td3-bc", "env.actors=0"];
        let run = fake_run(&dir, "off", &offline);
        std::fs::write(run.join("eval.csv"), "time_s,updates,version,mean_return,std_return,success,episodes\n1,1000,100,-900,1,0,5\n2,3000,300,-400,1,0,5\n").unwrap();
        // One from before evaluations were placed at updates (env_steps
        // only) is read, not refused.
        let old = fake_run(&dir, "old", &offline);
        let g = groups(&[run.clone(), old], false).unwrap();
        assert_eq!((g.len(), g[0].curves.len()), (1, 2), "same config: one group of both");
        assert_eq!((g[0].unit, g[0].budget), (Budget::Updates, 3000));
        assert_eq!(g[0].curves[0], [(1000.0, -900.0), (3000.0, -400.0)]);
        let out = dir.join("o.svg");
        plot(&[run], &out, false).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.contains("evaluation return, 3000 updates") && !svg.contains("env steps"), "an axis of updates");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
