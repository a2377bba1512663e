#!/usr/bin/env bash
# Where the learner's update time goes: samples `tcl bench learner` (no
# reference) with perf and sums the samples by kind of work. Needs `perf`
# (Debian: linux-perf) and a release build. Arguments go to
# `tcl bench learner`, e.g.
#   scripts/profile_learner.sh --task pen-touch --precision bf16 --iters 10 --rounds 1
set -euo pipefail
cd "$(dirname "$0")/.."
command -v perf >/dev/null || { echo "perf is not installed (apt-get install linux-perf)" >&2; exit 1; }
data="$(mktemp -d)/perf.data"
perf record -q -o "$data" ./target/release/tcl bench learner --no-reference "$@" | grep '^|'
perf report -i "$data" --no-children --sort dso,sym -g none --stdio 2>/dev/null | python3 -c '
import re, sys
kinds = [
    ("matrix products (MKL, oneDNN/AMX JIT kernels)", re.compile(r"\[JIT\]|mkl_blas|gemm|dnnl|brg|amx", re.I)),
    ("OpenMP fork/join and spin-waiting (libgomp)", re.compile(r"libgomp")),
    ("f32 <-> bf16 conversions", re.compile(r"reduced_float_copy|convert|cvt", re.I)),
    ("copies (contiguous, cat, fills)", re.compile(r"direct_copy|copy_kernel|cat_serial|fill_kernel|fill_non_native", re.I)),
    ("exp/tanh/sigmoid (MKL VML, Sleef)", re.compile(r"mkl_vml|Sleef|sigmoid|tanh", re.I)),
    ("memory: page faults, allocator (kernel, libc)", re.compile(r"\[kernel|libc\.so")),
    ("other elementwise and reductions (libtorch)", re.compile(r"libtorch_cpu|libc10")),
]
totals = {k: 0.0 for k, _ in kinds}
other = 0.0
for line in sys.stdin:
    m = re.match(r"\s*([\d.]+)%\s+(.*)", line)
    if not m:
        continue
    pct, rest = float(m.group(1)), m.group(2)
    for k, rx in kinds:
        if rx.search(rest):
            totals[k] += pct
            break
    else:
        other += pct
print("| kind of work | share of samples |")
print("|---|---|")
for k, _ in kinds:
    print(f"| {k} | {totals[k]:.1f}% |")
print(f"| everything else | {other:.1f}% |")
'
rm -rf "$(dirname "$data")"
