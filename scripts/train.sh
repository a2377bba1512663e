#!/usr/bin/env bash
# The main job: the default training run (set-up and build included).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo build --release -p deploy
config="${1:-deploy/configs/pendulum-p-td3-tcl.toml}"
target/release/tcl config check "$config"
target/release/tcl config show "$config"
