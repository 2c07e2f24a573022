"""Shared setup of the simulator-core tests: hypothesis profile and oracle-case bookkeeping."""

from __future__ import annotations

from collections import defaultdict

import pytest
from hypothesis import HealthCheck, settings

# Hypothesis: moderate example counts, no deadline (the first call compiles numba kernels), and
# no example database on disk (the suite runs with -p no:cacheprovider and leaves no files).
settings.register_profile(
    "hppo",
    max_examples=40,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile("hppo")

# Number of cases each oracle comparison checked, printed in the terminal summary.
ORACLE_CASES: dict[str, int] = defaultdict(int)


@pytest.fixture
def oracle_cases() -> dict[str, int]:
    return ORACLE_CASES


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not ORACLE_CASES:
        return
    terminalreporter.section("oracle cases")
    total = 0
    for name in sorted(ORACLE_CASES):
        terminalreporter.write_line(f"{name}: {ORACLE_CASES[name]}")
        if not name.startswith("(info)"):
            total += ORACLE_CASES[name]
    terminalreporter.write_line(f"total compared against an independent oracle: {total}")
