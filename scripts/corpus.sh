#!/usr/bin/env bash
# The development corpus (issue 12), parallel and resumable: see scripts/corpus.py --help.
# The whole corpus (20 parts x 8 scenarios x 3 seeds x 3 init modes) takes hours on 2 cores;
# --parts, --scenarios, --seeds, --inits and --frames pick a subset.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace -q
exec python3 scripts/corpus.py "$@"
