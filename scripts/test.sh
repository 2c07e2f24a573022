#!/usr/bin/env bash
# Install, lint, and run the test suite (the slow-marked learning checks are left out).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
ruff check src tests benchmarks
python -m pytest -q -m "not slow" "$@"
