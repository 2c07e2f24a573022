#!/usr/bin/env bash
# Install hppo-uav and its test tools into the current Python (3.11+).
# The pinned PyTorch goes first: on this project's machines torch==2.13.0 is the CPU build that lies on
# their disk, while an unpinned torch would pull a CUDA build of several GB.
set -euo pipefail
cd "$(dirname "$0")/.."
PIP="python -m pip --disable-pip-version-check -q"
$PIP install "torch==2.13.0"
$PIP install -e ".[test]"
