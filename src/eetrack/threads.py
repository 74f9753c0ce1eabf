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

:func:`parallel_chunks` is the one policy of the compiled kernels that split their items among
numba's threads (poses, points, particles): in chunks only with two threads or more and enough
work to pay for a parallel launch, else serially. Each chunk computes its items alone, so the
values do not depend on the chunks.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import cv2
import numba
from threadpoolctl import threadpool_limits

__all__ = ["parallel_chunks", "tracking_threads"]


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


def parallel_chunks(work: int, minimum: int, items: int | None = None,
                    per_thread: int = 1) -> int:
    """How many chunks a compiled kernel splits its items into; 0: run it serially.

    Parameters
    ----------
    work : int
        The call's work, in the kernel's unit (poses, points, samples).
    minimum : int
        The least work, in that unit, that pays for a parallel launch.
    items : int, optional
        The items the chunks split (with ``per_thread`` > 1: no more chunks than items).
    per_thread : int
        Chunks per thread (more than one balances uneven items).

    Returns
    -------
    int
        0 with one numba thread or less work than ``minimum``; else numba's threads times
        ``per_thread``, at most ``items``.
    """
    threads = numba.get_num_threads()
    if threads < 2 or work < minimum:
        return 0
    chunks = per_thread * threads
    return chunks if items is None else min(items, chunks)
