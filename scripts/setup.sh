#!/usr/bin/env bash
# One-time, idempotent set-up: a project-local Python venv with the pinned
# wheels that provide libtorch and MuJoCo (plus asset packages), the Debian
# packages for headless rendering, HDF5 (Minari datasets) and iproute2 (the
# tests' network hosts), and links the build reads.
# Fast when already done: it checks a stamp of this file's pins first.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
# The stamp holds the set-up version; bump it when the lists below change.
version=7
stamp="$venv/.tcl-setup-done"
pins=(torch==2.15.0 mujoco==3.17.0)
assets=(gymnasium-robotics==1.4.2 dm-control==1.0.50)
extras=(numpy==2.4.6 gymnasium==1.4.0 box2d==2.3.10 pygame==2.6.1 safetensors==0.8.0
        imageio==2.38.2 packaging==26.4 pettingzoo==1.28.0 dm-env==2.0 dm-tree==0.1.10
        lxml==6.2.1 scipy==1.17.1 pyparsing==3.3.3 protobuf==7.37.0 minari==0.5.4 h5py==3.16.0
        tensorboard==2.21.0 tensorboard-data-server==0.7.2 grpcio==1.86.0 Markdown==3.11.4 Werkzeug==3.1.9)
debs=(libegl1 libegl-mesa0 libgl1-mesa-dri cmake libhdf5-dev pkg-config iproute2)

if [ "$(cat "$stamp" 2>/dev/null)" = "$version" ] && [ -e "$venv/mujoco-link/libmujoco.so" ] && [ -e "$venv/libtorch/lib/libtorch_cpu.so" ]; then
  exit 0
fi

say() { printf 'tcl setup: %s\n' "$*" >&2; }

missing=()
for p in "${debs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
# Debian's python3 makes venvs only with python3-venv (ensurepip).
python3 -c "import ensurepip" >/dev/null 2>&1 || missing+=(python3-venv)
if [ "${#missing[@]}" -gt 0 ]; then
  say "installing Debian packages: ${missing[*]}"
  if [ "$(id -u)" = 0 ]; then s=""; else s="sudo"; fi
  $s apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $s apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if [ ! -x "$venv/bin/python" ]; then
  say "creating venv at .venv"
  python3 -m venv "$venv"
fi
py="$venv/bin/python"
say "installing pinned wheels (first time: several minutes)"
"$py" -m pip install -q --disable-pip-version-check "${pins[@]}" "${extras[@]}"
"$py" -m pip install -q --disable-pip-version-check --no-deps "${assets[@]}"

# MuJoCo: mujoco-rs wants a directory holding an unversioned libmujoco.so.
mjdir="$("$py" -c 'import mujoco, os; print(os.path.dirname(mujoco.__file__))')"
mkdir -p "$venv/mujoco-link"
ln -sf "$mjdir/libmujoco.so.3.17.0" "$venv/mujoco-link/libmujoco.so"
ln -sf "$mjdir/libmujoco.so.3.17.0" "$venv/mujoco-link/libmujoco.so.3.17.0"
# libtorch: tch's build reads LIBTORCH=.venv/libtorch (see .cargo/config.toml).
tdir="$("$py" -c 'import torch, os; assert torch.__version__.startswith("2.15.0"), torch.__version__; print(os.path.dirname(torch.__file__))')"
ln -sfn "$tdir" "$venv/libtorch"
echo "$version" > "$stamp"
say "done"
