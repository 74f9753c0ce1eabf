"""Golden values: a short ``apf`` run gives the joints recorded in the repository (issue #15).

The tracking path is bitwise reproducible: same seed, same bits on every x86-64 CPU (OpenBLAS
core type, NumPy's AVX-512 or AVX2 loops) and thread count (see test_reproducibility.py). So
the recorded joints are compared to ``GOLDEN_ATOL_M = 1e-9`` m: the tolerance is not there for
rounding differences between machines (there are none), only for drift between dependency versions
(NumPy, SciPy, numba, OpenCV, the C library). A real change of the numerics fails by far more.

The rendered sequence comes from :func:`eetrack.synthetic.sequences.synthesize`, whose pixels are
checked against a recorded digest. Its float metadata is not bitwise reproducible across machines
(``Camera.look_at`` uses BLAS, the gait generator NumPy's SIMD transcendental functions), so
the test tracks with the cameras and ground truth recorded next to the golden joints. They must
agree with the synthesised ones to 1e-12.

Regenerate the file after an intended change of the numerics, and say why in the commit::

    EETRACK_UPDATE_GOLDEN=1 .venv/bin/python -m pytest -q tests/test_golden.py
"""

import dataclasses
import hashlib
import os
from pathlib import Path

import cv2
import numba
import numpy as np
import pytest
import scipy

from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder
from eetrack.synthetic.sequences import synthesize

GOLDEN = Path(__file__).resolve().parent / "data" / "golden_apf.npz"
UPDATE = os.environ.get("EETRACK_UPDATE_GOLDEN") == "1"
GOLDEN_ATOL_M = 1e-9
CONFIG = TrackConfig(method="apf", particles=200, layers=5, seed=0)
N_FRAMES, N_CAMERAS, SIZE, SEQUENCE_SEED = 10, 3, (320, 240), 3


def _versions() -> str:
    return (f"numpy {np.__version__}, scipy {scipy.__version__}, numba {numba.__version__}, "
            f"opencv {cv2.__version__}")


def _pixel_digest(seq) -> str:
    h = hashlib.sha256()
    for t in range(seq.n_frames):
        for c in range(len(seq.cameras)):
            h.update(np.ascontiguousarray(seq.image(t, c)).tobytes())
    return h.hexdigest()


def _camera_arrays(cameras) -> dict[str, np.ndarray]:
    return {f"camera_{k}": np.stack([getattr(cam, k) for cam in cameras])
            for k in ("K", "R", "t", "dist")}


def _write_golden(seq, result) -> None:
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez(GOLDEN, joints=result.joints, groundtruth=seq.groundtruth.joints,
             pixels_sha256=np.array(_pixel_digest(seq)), versions=np.array(_versions()),
             **_camera_arrays(seq.cameras))


def test_apf_reproduces_the_recorded_joints(tmp_path):
    path = synthesize(tmp_path / "walk", n_frames=N_FRAMES, n_cameras=N_CAMERAS,
                      seed=SEQUENCE_SEED, size=SIZE)
    with SequenceFolder.open(path) as seq:
        if UPDATE:
            _write_golden(seq, track(seq, CONFIG))
            pytest.skip(f"rewrote {GOLDEN} ({_versions()})")
        golden = np.load(GOLDEN)
        recorded = f"recorded with {golden['versions']}, running {_versions()}"
        assert _pixel_digest(seq) == str(golden["pixels_sha256"]), (
            f"the rendered sequence changed ({recorded}): regenerate the golden values only if "
            "the renderer was meant to change")
        for key, value in _camera_arrays(seq.cameras).items():
            np.testing.assert_allclose(value, golden[key], rtol=0, atol=1e-12, err_msg=key)
        np.testing.assert_allclose(seq.groundtruth.joints, golden["groundtruth"], rtol=0,
                                   atol=1e-12)
        # track with the recorded float inputs, identical on every machine
        seq.cameras = [dataclasses.replace(cam, K=K, R=R, t=t, dist=d) for cam, K, R, t, d in
                       zip(seq.cameras, golden["camera_K"], golden["camera_R"],
                           golden["camera_t"], golden["camera_dist"], strict=True)]
        seq.groundtruth = dataclasses.replace(seq.groundtruth, joints=golden["groundtruth"])
        result = track(seq, CONFIG)
    assert result.joints.shape == golden["joints"].shape == (N_FRAMES, 15, 3)
    np.testing.assert_allclose(result.joints, golden["joints"], rtol=0, atol=GOLDEN_ATOL_M,
                               err_msg=recorded)
