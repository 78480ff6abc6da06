#!/usr/bin/env bash
# The test command: formatting, lints, then every test of the workspace in release mode (the
# geometry tests are heavy in debug). Reads the real meshes from ../shared/data (or
# $SUPERPOSE_SHARED_DATA).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh

cargo fmt --all -- --check
cargo clippy --release --workspace --all-targets -- -D warnings
cargo test --release --workspace
