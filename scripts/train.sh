#!/usr/bin/env bash
# The main job: the default training run (TD3+TCL on pendulum-p, 2 actors),
# set-up and build included. Ends with the curve PNG path and the eval result.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo build --release -p deploy
exec target/release/tcl launch "${1:-deploy/configs/pendulum-p/td3-tcl.toml}"
