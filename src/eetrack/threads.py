"""The thread pools of a tracking run: numba's, and no others.

The tracker's parallel work is numba's: its kernels are parallel over particles, and the
features of the cameras are computed in as many threads as numba has
(:mod:`eetrack.observation.image.features`). OpenBLAS and OpenCV keep pools of their own, sized to
every core. Inside a frame they get only small calls (the eigen-template projections of the
limb patches, ``cv2.remap`` and Canny on one image), and their threads then compete with
numba's for the same cores: OpenBLAS's threads spin while they wait for work. On the 2-core
development machine (docs/performance.md), with numba at 1 thread, an ``ee`` run used 1.3-1.4
cores' worth of CPU time for no gain in wall time, and with numba at 2 threads it was 10-20 %
slower than with the other pools at one thread (CHANGELOG.md, the speed work).

:func:`tracking_threads` therefore runs BLAS and OpenCV on one thread for the duration of a run
and gives them back their previous sizes afterwards: numba's thread count (``NUMBA_NUM_THREADS``,
:func:`numba.set_num_threads`) is then the number of cores a run uses.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import cv2
from threadpoolctl import threadpool_limits

__all__ = ["tracking_threads"]


@contextmanager
def tracking_threads() -> Iterator[None]:
    """BLAS and OpenCV on one thread inside the block; their previous sizes after it.

    Numba's thread count is left as it is. The values do not depend on these pools (the golden
    run is the same with and without them).
    """
    previous = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        cv2.setNumThreads(previous)
