"""A tracking run uses numba's threads only: BLAS and OpenCV on one thread meanwhile."""

import cv2
import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from eetrack.inference import tracker as tracker_module
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder
from eetrack.threads import tracking_threads


def _blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


@pytest.fixture
def two_thread_pools():
    """OpenCV and BLAS at 2 threads (as on a 2-core machine), whatever the test machine has."""
    np.ones((4, 4)) @ np.ones((4, 4))  # BLAS loaded
    if not _blas_threads():
        pytest.skip("threadpoolctl finds no BLAS thread pool in this NumPy build")
    with threadpool_limits(limits=2, user_api="blas"):
        if set(_blas_threads()) != {2}:
            pytest.skip("this BLAS does not take a thread count of 2")
        before = cv2.getNumThreads()
        cv2.setNumThreads(2)
        try:
            yield
        finally:
            cv2.setNumThreads(before)


def test_pools_are_one_thread_inside_and_restored_after(two_thread_pools):
    assert cv2.getNumThreads() == 2 and set(_blas_threads()) == {2}
    with tracking_threads():
        assert cv2.getNumThreads() == 1
        assert set(_blas_threads()) == {1}
    assert cv2.getNumThreads() == 2 and set(_blas_threads()) == {2}


def test_pools_restored_after_an_error(two_thread_pools):
    with pytest.raises(RuntimeError), tracking_threads():
        raise RuntimeError("inside the run")
    assert cv2.getNumThreads() == 2 and set(_blas_threads()) == {2}


def test_track_runs_with_one_thread_pools(two_thread_pools, small_sequence, monkeypatch):
    seen = []
    original = tracker_module.FeatureExtractor.__call__

    def features(self, t):  # called for every tracked frame
        seen.append((cv2.getNumThreads(), tuple(_blas_threads())))
        return original(self, t)

    monkeypatch.setattr(tracker_module.FeatureExtractor, "__call__", features)
    with SequenceFolder.open(small_sequence) as seq:
        track(seq, TrackConfig(method="apf", particles=20, layers=2), range(3))
    assert len(seen) >= 2 and all(cv == 1 and set(blas) == {1} for cv, blas in seen)
    assert cv2.getNumThreads() == 2


def test_the_chunk_policy_is_serial_with_one_thread_or_little_work(monkeypatch):
    import numba

    from eetrack import threads

    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)
    assert threads.parallel_chunks(10**6, 100) == 0  # one thread: never in chunks
    monkeypatch.setattr(numba, "get_num_threads", lambda: 3)
    assert threads.parallel_chunks(99, 100) == 0  # too little work for a launch
    assert threads.parallel_chunks(100, 100) == 3  # one chunk per thread
    assert threads.parallel_chunks(100, 100, items=50, per_thread=4) == 12
    assert threads.parallel_chunks(100, 100, items=5, per_thread=4) == 5  # no empty chunks
