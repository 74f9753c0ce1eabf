"""The similarity alignment (Umeyama) and the camera comparison built on it."""

import cv2
import numpy as np
import pytest

from eetrack.geometry.alignment import camera_errors, similarity_transform
from eetrack.geometry.cameras import Camera


def _similarity(rng):
    return 0.5 + rng.uniform(), cv2.Rodrigues(rng.normal(size=3))[0], rng.normal(size=3)


def test_a_similarity_is_recovered_exactly():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 3))
    s, R, t = _similarity(rng)
    got = similarity_transform(a, s * a @ R.T + t)
    np.testing.assert_allclose(got[0], s, rtol=1e-12)
    np.testing.assert_allclose(got[1], R, atol=1e-12)
    np.testing.assert_allclose(got[2], t, atol=1e-12)
    _, R_rigid, _ = similarity_transform(a, a @ R.T, scale=False)
    assert np.linalg.det(R_rigid) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="N >= 3"):
        similarity_transform(a[:2], a[:2])


def test_camera_errors_vanish_for_the_same_cameras_in_another_world():
    rng = np.random.default_rng(1)
    truth = [Camera.look_at(f"c{i}", (640, 480), 500 + 10 * i, rng.normal(size=3) * 3,
                            [0, 0, 1]) for i in range(4)]
    s, R, t = _similarity(rng)  # world_b = s R world_a + t: the cameras seen from another world
    moved = [Camera(c.name, c.size, c.K, c.dist, c.R @ R.T, s * c.t - c.R @ R.T @ t)
             for c in truth]
    err = camera_errors(moved, truth)
    assert err["scale"] == pytest.approx(1 / s)
    for key in ("focal_pct", "principal_px", "centre_mm", "rotation_deg"):
        assert np.abs(err[key]).max() < 1e-6
    K = truth[2].K.copy()
    K[0, 0] *= 1.01
    K[0, 2] += 3.0
    moved[2] = Camera("c2", (640, 480), K, moved[2].dist, moved[2].R, moved[2].t)
    err = camera_errors(moved, truth)
    assert err["focal_pct"][2] == pytest.approx(1.0) and err["principal_px"][2] == pytest.approx(3)
