import numba
import torch

from hppo_uav.threads import limit_threads


def test_limit_threads_caps_torch_and_numba_and_never_exceeds_the_cores():
    before = torch.get_num_threads(), numba.get_num_threads()
    try:
        limit_threads(1)
        assert (torch.get_num_threads(), numba.get_num_threads()) == (1, 1)
        limit_threads(10_000)  # more than the machine has: numba stays at its core count
        assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    finally:
        torch.set_num_threads(before[0])
        numba.set_num_threads(before[1])
