"""Shared test fixtures."""

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """The read-only shared data folder (sibling ``shared/data`` of the repository), or skip."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA.resolve()}")
    return SHARED_DATA.resolve()


@pytest.fixture(scope="session")
def small_sequence(tmp_path_factory) -> Path:
    """A rendered 24-frame synthetic walk, 3 cameras at 320x240 (written once per session)."""
    from eetrack.synthetic.sequences import synthesize

    return synthesize(tmp_path_factory.mktemp("seq") / "walk", n_frames=24, n_cameras=3,
                      seed=5, size=(320, 240))


@pytest.fixture
def two_threads():
    """Run with two numba threads, restored afterwards; skip where numba cannot have two.

    Prefetching and the chunked parallel paths of the kernels are off with one thread.
    """
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has fewer than 2 threads here")
    before = numba.get_num_threads()
    numba.set_num_threads(2)
    yield
    numba.set_num_threads(before)
