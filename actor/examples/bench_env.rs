//! Env steps per second per task, Rust next to Python Gymnasium on the same
//! machine in the same run (the Python side needs the project venv).
//!
//! `cargo run --release -p actor --example bench_env -- [SECONDS] [TASK...]`

fn main() {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().map(|s| s.parse().expect("SECONDS is a number")).unwrap_or(3.0);
    let mut tasks: Vec<String> = args.collect();
    if tasks.is_empty() {
        tasks = actor::tasks().iter().map(|t| t.name.to_string()).collect();
    }
    println!("{:<16} {:>14} {:>14} {:>8}", "task", "rust steps/s", "python steps/s", "ratio");
    for task in &tasks {
        let rust = actor::bench::env_steps(task, seconds).unwrap_or_else(|e| panic!("{e}"));
        let (py, ratio) = match actor::bench::python_env_steps(task, seconds) {
            Ok(p) => (format!("{:.0}", p.steps_per_s()), format!("{:.1}x", rust.steps_per_s() / p.steps_per_s())),
            Err(e) => {
                eprintln!("python side of {task}: {e}");
                ("-".into(), "-".into())
            }
        };
        println!("{:<16} {:>14.0} {:>14} {:>8}", task, rust.steps_per_s(), py, ratio);
    }
}
