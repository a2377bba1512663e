#!/usr/bin/env bash
# The learner's GPU check, at most ~10 minutes, for a CUDA machine on which
# scripts/setup.sh has run (the venv's libtorch has CUDA) and the project
# builds. Results go to $OUT (default target/device-check), one file each:
#   1. nvidia-smi and the torch build;
#   2. tcl bench learner on cuda, bf16 and f32, pen-touch sizes, next to the
#      PyTorch reference on the same GPU (fused nn.LSTM, f32 and autocast);
#   3. the same for quadruped-walk-pixels (CNN encoders, batch 64 x 8+8);
#   4. a 2k-step pendulum-p launch with learner.device = "cuda";
#   5. the first cell of the pixel sweep (quadruped-walk-pixels td3-tcl,
#      2k env steps) to time a pixel run on the GPU.
# Each step has its own time limit; a failed step is recorded and the next
# one runs. Exit status: the number of failed steps.
set -uo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-target/device-check}"
mkdir -p "$out"
tcl=./target/release/tcl
failed=0
step() {
  local name=$1 limit=$2
  shift 2
  echo "== $name (limit ${limit}s)" | tee -a "$out/summary.txt"
  if timeout "$limit" "$@" >"$out/$name.txt" 2>&1; then
    echo "   ok" | tee -a "$out/summary.txt"
  else
    echo "   FAILED ($?), see $name.txt" | tee -a "$out/summary.txt"
    failed=$((failed + 1))
  fi
  tail -n 12 "$out/$name.txt"
}
step gpu 30 bash -c 'nvidia-smi && .venv/bin/python -c "import torch; print(torch.__version__, torch.version.cuda, torch.cuda.get_device_name(0))"'
step build 240 cargo build --release -p deploy
step bench-pen-touch 120 "$tcl" bench learner --device cuda --precision bf16,f32 --rounds 3 --iters 20
step bench-pixels 90 "$tcl" bench learner --device cuda --task quadruped-walk-pixels --batch 64 --l1 8 --l2 8 --precision bf16,f32 --rounds 2 --iters 5 --no-reference
step launch-pendulum 120 "$tcl" launch deploy/configs/pendulum-p/td3-tcl.toml --set learner.device=cuda --set actor.total_env_steps=2000 --set metrics.base_port=0 --set run.runs_dir="$out/runs"
step pixels-cell 120 "$tcl" launch deploy/configs/quadruped-walk-pixels/td3-tcl.toml --set learner.device=cuda --set actor.total_env_steps=2000 --set metrics.base_port=0 --set run.runs_dir="$out/runs"
exit "$failed"
