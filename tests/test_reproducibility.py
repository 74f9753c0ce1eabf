"""Same seed, same bits on any CPU and thread count (issue #15).

The annealed filter turns a one-ulp difference into a different trajectory within a few frames,
so the arithmetic of the tracking path must not depend on OpenBLAS's kernel (chosen per CPU),
NumPy's SIMD dispatch (AVX-512 or AVX2), OpenCV's or the thread counts. Each emulated machine
runs the path's building blocks in a subprocess; their results must agree bit for bit.

Not emulated: the C library's own choice of FMA-compiled ``sin``/``cos``/``exp``/``log`` on CPUs
with AVX2 and FMA. A CPU without them gets other last bits from glibc (docs/development.md,
Reproducibility), so the claim is for x86-64 CPUs with AVX2 and FMA.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

SCRIPT = r"""
import hashlib, sys
import numpy as np
from eetrack.inference import filters
from eetrack.geometry.body import BodyShape, N_DOF, forward_kinematics, pose_limits
from eetrack.geometry.cameras import Camera
from eetrack.geometry.kinematics import pose_from_joints
from eetrack.observation.image.features import FeatureConfig, distance_map, edge_map
from eetrack.observation.keypoints.keypoint_term import KeypointConfig, KeypointObservation
from eetrack.observation.keypoints.triangulation import triangulate_points

rng = np.random.default_rng(1)
shape = BodyShape()
lo, hi = pose_limits()
poses = np.clip(rng.normal(scale=0.3, size=(800, N_DOF)), lo + 1e-3, hi - 1e-3)
poses[:, :3] = rng.uniform(-1, 1, size=(800, 3))
joints = forward_kinematics(poses, shape)
# a calibrated camera as read from a file (Camera.look_at computes t with BLAS)
K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
R = np.array([[0.0, 1, 0], [0, 0, -1], [-1, 0, 0]])
cam = Camera(name="c", size=(640, 480), K=K, dist=np.array([-0.1, 0.01, 0.0, 0.0, 0.0]), R=R,
             t=np.array([0.1, 0.9, 4.0]))
pix = cam.project(joints)
fit, _ = pose_from_joints(joints[0], shape)
detections = KeypointObservation([cam], pix[:1] + rng.normal(0, 4.0, (1, 15, 2)),
                                 rng.uniform(0.2, 1.0, (1, 15)), KeypointConfig())
keypoint_term = detections(joints)
# the automatic start and the recovery triangulate keypoints (undistortion, DLT)
side = Camera(name="d", size=(640, 480), K=K, dist=np.array([0.05, -0.01, 0.001, 0.0, 0.0]),
              R=np.array([[-1.0, 0, 0], [0, 0, -1], [0, -1, 0]]), t=np.array([0.2, 0.8, 4.5]))
points = joints[:20].reshape(-1, 3)
seen = np.stack([c.project(points) for c in (cam, side)]) + rng.normal(0, 2.0, (2, 300, 2))
triangulated = triangulate_points(seen, np.full((2, 300), 0.9), [cam, side], min_views=2).points

def loglik(x):
    return -np.sum(x[:, :6] ** 2 * (1.0 + 0.1 * x[:, :6] ** 2), axis=1) * 50.0  # no np.exp

def propagate(x, scale, rng):
    return x + rng.standard_normal(x.shape) * 0.05 * scale

step = filters.annealed_step(poses, np.zeros(800), propagate, loglik, np.random.default_rng(2),
                             layers=5)
edges = rng.random((120, 160)) < 0.01
image = (rng.random((120, 160, 3)) * 255).astype(np.uint8)  # OpenCV's blur and Canny
h = hashlib.sha256()
for a in (joints, pix, fit, keypoint_term, triangulated, step.particles, step.logw, step.estimate,
          np.array(step.betas), distance_map(edges, 25.0), edge_map(image, FeatureConfig())):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def _avx512_features() -> list[str]:
    """NumPy's dispatched targets above AVX2 (their names changed with NumPy 2.4)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__ as dispatch

    return [f for f in dispatch if f.startswith(("AVX512", "X86_V4"))]


def _run(env: dict[str, str]) -> str:
    full = {**os.environ, **env}
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=full, capture_output=True,
                         text=True, check=True, timeout=300)
    return out.stdout.strip()


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"),
                    reason="the OpenBLAS core types emulated are x86's")
def test_tracking_arithmetic_is_the_same_on_every_machine():
    machines = {
        "this machine": {},
        "no FMA (OpenBLAS Prescott kernels, OpenCV without AVX), 1 thread": {
            "OPENBLAS_CORETYPE": "Prescott", "OPENBLAS_NUM_THREADS": "1",
            "NUMBA_NUM_THREADS": "1", "OPENCV_CPU_DISABLE": "AVX2,FMA3,AVX"},
    }
    from numpy._core._multiarray_umath import __cpu_features__ as cpu

    if cpu.get("AVX2") and cpu.get("FMA3"):
        machines["AVX2 (OpenBLAS Haswell kernels)"] = {"OPENBLAS_CORETYPE": "Haswell"}
    if _avx512_features() and cpu.get("AVX2") and cpu.get("FMA3"):
        machines["AVX2 NumPy, Zen kernels"] = {
            "OPENBLAS_CORETYPE": "Zen",
            "NPY_DISABLE_CPU_FEATURES": " ".join(_avx512_features())}
    digests = {name: _run(env) for name, env in machines.items()}
    assert all(len(d) == 64 for d in digests.values()), digests
    assert len(set(digests.values())) == 1, digests
