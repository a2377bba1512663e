#!/usr/bin/env python3
"""Soak benchmark: one long run with the replay's capacity below its steps.

    .venv/bin/python scripts/soak.py [--minutes 60] [--capacity 10000]
        [--config deploy/configs/pendulum-p/td3-tcl.toml] [--every 30]

Launches `tcl launch CONFIG` (until stopped, free metrics ports) and every
`--every` seconds samples each process of the run (the launcher and its
children): resident memory (VmRSS), open file descriptors, and the bytes of
/dev/shm. Writes `soak.csv` in the run directory and prints the growth of
each process's RSS from the sample where the replay became full (env steps
>= capacity) to the end; the goal is < 5% after the replay is full.
"""
import argparse
import csv
import os
import pathlib
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent


def role(cmd):
    """The process's role from its command line (tcl SUB ...)."""
    parts = cmd.split()
    if "launch" in parts:
        return "launcher"
    for r in ("replay", "learner"):
        if r in parts:
            return r
    if "actor" in parts:
        i = parts.index("--actor") + 1 if "--actor" in parts else None
        return f"actor-{parts[i]}" if i else "actor"
    return None


def processes(launcher_pid, key):
    """(role, pid) of the launcher and of every process naming the run."""
    out = [("launcher", launcher_pid)]
    for e in pathlib.Path("/proc").iterdir():
        if not e.name.isdigit() or int(e.name) == launcher_pid:
            continue
        try:
            cmd = (e / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if key in cmd:
            r = role(cmd)
            if r:
                out.append((r, int(e.name)))
    return out


def rss_kb(pid):
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def fds(pid):
    return len(os.listdir(f"/proc/{pid}/fd"))


def shm_bytes():
    total = 0
    for e in os.scandir("/dev/shm"):
        try:
            total += e.stat(follow_symlinks=False).st_blocks * 512
        except OSError:
            pass
    return total


def env_steps(run):
    """Env steps of the last complete metrics.csv row."""
    try:
        text = (run / "metrics.csv").read_text()
    except OSError:
        return 0
    rows = [l for l in text.rsplit("\n", 1)[0].splitlines() if l and not l.startswith("time_s")]
    return int(rows[-1].split(",")[1]) if rows else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60)
    ap.add_argument("--capacity", type=int, default=10000)
    ap.add_argument("--config", default="deploy/configs/pendulum-p/td3-tcl.toml")
    ap.add_argument("--every", type=float, default=30)
    ap.add_argument("--runs-dir", default="runs/soak")
    a = ap.parse_args()
    tcl = ROOT / "target/release/tcl"
    cmd = [str(tcl), "launch", a.config, "--quiet",
           "--set", f"replay.capacity={a.capacity}", "--set", "actor.total_env_steps=0",
           "--set", "metrics.base_port=0", "--set", f"run.runs_dir={a.runs_dir}", "--set", "run.name=soak"]
    runs = ROOT / a.runs_dir
    before = set(runs.glob("soak*"))
    launcher = subprocess.Popen(cmd, cwd=ROOT)
    run = None
    for _ in range(120):
        new = set(runs.glob("soak*")) - before
        if new:
            run = sorted(new)[-1]
            break
        time.sleep(0.5)
    if run is None:
        launcher.send_signal(signal.SIGINT)
        sys.exit("soak: no run directory appeared")
    key = run.name
    rows, t0, full_at = [], time.time(), None
    try:
        while time.time() - t0 < a.minutes * 60 and launcher.poll() is None:
            steps = env_steps(run)
            if full_at is None and steps >= a.capacity:
                full_at = len(rows)
            t = round(time.time() - t0, 1)
            shm = shm_bytes()
            for r, pid in processes(launcher.pid, key):
                try:
                    rows.append({"time_s": t, "env_steps": steps, "role": r, "pid": pid, "rss_kb": rss_kb(pid), "fds": fds(pid), "shm_bytes": shm})
                except OSError:
                    pass
            time.sleep(a.every)
    finally:
        launcher.send_signal(signal.SIGINT)
        launcher.wait()
    if not rows:
        sys.exit("soak: no sample taken")
    with open(run / "soak.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    print(f"soak: {run}/soak.csv, {rows[-1]['time_s'] / 60:.1f} min, {rows[-1]['env_steps']} env steps, capacity {a.capacity}")
    if full_at is None:
        print("soak: the replay never filled; raise --minutes or lower --capacity")
        return
    t_full = rows[full_at]["time_s"]
    print(f"replay full at {t_full / 60:.1f} min; from there to the end (goal: RSS growth < 5%):")
    roles = sorted({r["role"] for r in rows})
    for r in roles:
        mine = [x for x in rows if x["role"] == r and x["time_s"] >= t_full]
        if len(mine) < 2 or mine[0]["pid"] != mine[-1]["pid"]:
            print(f"  {r}: restarted or too few samples")
            continue
        g = 100.0 * (mine[-1]["rss_kb"] - mine[0]["rss_kb"]) / max(mine[0]["rss_kb"], 1)
        peak = max(x["rss_kb"] for x in mine)
        print(f"  {r}: RSS {mine[0]['rss_kb'] / 1024:.1f} -> {mine[-1]['rss_kb'] / 1024:.1f} MiB ({g:+.2f}%, peak {peak / 1024:.1f}), fds {mine[0]['fds']} -> {mine[-1]['fds']}")
    s = [x["shm_bytes"] for x in rows if x["time_s"] >= t_full]
    print(f"  /dev/shm: {s[0] / 2**20:.1f} -> {s[-1] / 2**20:.1f} MiB")


if __name__ == "__main__":
    main()
