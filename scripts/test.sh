#!/usr/bin/env bash
# The whole test suite: set-up if needed, then every crate's tests (release).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
exec cargo test --release --workspace "$@"
