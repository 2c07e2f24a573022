#!/usr/bin/env bash
# The main job on shipped defaults: install, then fly the default controller on paper-5,
# print the table and write out/demo.png and out/demo.gif.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
hppo-uav demo "$@"
