"""Run eetrack's CUDA kernels in numba-cuda's simulator, without a GPU.

    NUMBA_ENABLE_CUDASIM=1 python tests/cuda_simulator.py benchmarks/bench_cuda.py --quick
    NUMBA_ENABLE_CUDASIM=1 python tests/cuda_simulator.py \
        -m pytest tests/observation/image/test_cuda_backend.py

The simulator (``NUMBA_ENABLE_CUDASIM=1``, read when numba is imported) runs a kernel as Python,
one thread per CUDA thread, and hands it its arrays wrapped in objects that numba's compiled
functions cannot take. The kernels of :mod:`eetrack.observation.image.cuda_backend` call such
functions (the per-view functions of the CPU kernels), so :func:`hand_over_arrays` makes the
simulator hand over the arrays themselves. The simulated threads then run the CPU's compiled
code: values equal the CPU kernels' to the bit, and what the simulator checks is the rest (the
kernels as launched, the host side). ``tests/observation/image/test_cuda_backend.py`` uses it;
run by hand as above, it runs a script or a module (``-m``) with its arguments under the simulator.
"""

from __future__ import annotations

import os
import runpy
import sys
from pathlib import Path


def hand_over_arrays() -> None:
    """Make the simulator pass kernels their arrays instead of its wrappers of them.

    Raises
    ------
    RuntimeError
        When the simulator is not on (``NUMBA_ENABLE_CUDASIM=1`` must be set before numba is
        imported).
    """
    if os.environ.get("NUMBA_ENABLE_CUDASIM") != "1":
        raise RuntimeError("set NUMBA_ENABLE_CUDASIM=1 in the environment first")
    from numba.cuda.simulator import kernel

    kernel.FakeWithinKernelCUDAArray = lambda array: array._ary  # a FakeCUDAArray's array


def main(argv: list[str]) -> None:
    """Run ``SCRIPT ARGS...`` or ``-m MODULE ARGS...`` under the simulator."""
    try:
        hand_over_arrays()
    except RuntimeError as err:
        sys.exit(f"cuda_simulator: {err}")
    if len(argv) >= 2 and argv[0] == "-m":
        sys.argv = argv[1:]
        runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
    elif argv:
        sys.argv = argv
        sys.path.insert(0, str(Path(argv[0]).resolve().parent))
        runpy.run_path(argv[0], run_name="__main__")
    else:
        sys.exit("usage: cuda_simulator.py SCRIPT [ARGS...] | -m MODULE [ARGS...]")


if __name__ == "__main__":
    main(sys.argv[1:])
