"""One knob for the threads of a run: torch's and the world's numba kernels.

A run given ``n`` torch threads gets at most ``n`` numba threads too. Numba's default is one thread
per core, and its OpenMP workers spin between the world's parallel kernels, so two runs sharing two
cores would otherwise keep four threads busy and each run slower (``benchmarks/bench_workers.py``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


def limit_threads(n: int) -> None:
    """Set torch's intra-op threads to ``n`` and numba's to ``min(n, cores)``."""
    import numba
    import torch

    torch.set_num_threads(n)
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads (``n`` <= 0: leave them as they are).

    The rollout's forward passes are a batch of one row per env: on one thread they cost about as
    much as on two, and they never stall at a barrier waiting for a core that another process
    holds. Same results: each row of a matrix product is computed alike on any number of threads
    (``tests/test_engine.py`` checks a short run)."""
    import torch

    before = torch.get_num_threads()
    if n > 0 and n != before:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)
