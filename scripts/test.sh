#!/usr/bin/env bash
# Install, lint, and run the test suite (the slow-marked learning checks are left out).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
# The replay page's browser test (tests/test_replay_browser.py) needs a headless Chromium: Debian's
# package, installed here (not in install.sh, which the demo runs too) unless one is on PATH.
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1; then
        SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
        $SUDO apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium
    else
        echo "scripts/test.sh: no apt-get; install Chromium yourself for the replay page's browser test" >&2
    fi
fi
ruff check src tests benchmarks
python -m pytest -q -m "not slow" "$@"
