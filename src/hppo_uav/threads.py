"""One knob for the threads of a run: torch's and the world's numba kernels.

A run given ``n`` torch threads gets at most ``n`` numba threads too. Numba's default is one thread
per core, and its OpenMP workers spin between the world's parallel kernels, so two runs sharing two
cores would otherwise keep four threads busy and each run slower (``benchmarks/bench_workers.py``).
"""

from __future__ import annotations


def limit_threads(n: int) -> None:
    """Set torch's intra-op threads to ``n`` and numba's to ``min(n, cores)``."""
    import numba
    import torch

    torch.set_num_threads(n)
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
