"""The compiled truncated distance transform against scipy's exact one, bit for bit."""

import numpy as np
import pytest
from scipy import ndimage

from eetrack.observation.image import distance_transform
from eetrack.observation.image.distance_transform import truncated_distance
from eetrack.observation.image.features import distance_map


@pytest.mark.parametrize("density", [0.0005, 0.01, 0.2, 0.7])
@pytest.mark.parametrize("max_distance", [2.5, 7.0, 25.0, 1e6])
@pytest.mark.parametrize("row_pass", ["default", "envelope", "window"])
def test_truncated_distances_equal_scipy_edt(density, max_distance, row_pass, monkeypatch):
    # the default takes the windowed row pass up to WINDOW_MAX_CAP and the envelope above it;
    # each is also forced on every truncation
    if row_pass != "default":
        monkeypatch.setattr(distance_transform, "WINDOW_MAX_CAP",
                            0 if row_pass == "envelope" else 10 ** 9)
    rng = np.random.default_rng(int(density * 1e4))
    for _ in range(15):
        H, W = rng.integers(1, 90, 2)
        edges = rng.random((H, W)) < density
        edges[rng.integers(H), rng.integers(W)] = True  # at least one edge pixel
        d = truncated_distance(edges, max_distance)
        assert d.dtype == np.float32 and d.shape == (H, W)
        assert np.all(d[edges] == 0) and np.all(d[~edges] > 0)
        ref = np.minimum(ndimage.distance_transform_edt(~edges), max_distance)
        assert np.array_equal(d, ref.astype(np.float32))
        if max_distance < 10 and density < 0.05:  # the truncation is reached
            assert np.any(d == np.float32(max_distance)) or H * W < 40


def test_single_edge_pixel_gives_euclidean_distances():
    edges = np.zeros((7, 11), dtype=bool)
    edges[2, 8] = True
    ys, xs = np.mgrid[0:7, 0:11]
    exact = np.sqrt((xs - 8.0) ** 2 + (ys - 2.0) ** 2)
    assert np.array_equal(truncated_distance(edges, 100.0), exact.astype(np.float32))
    assert np.array_equal(truncated_distance(edges, 3.0), np.minimum(exact, 3.0).astype(np.float32))


def test_distance_map_truncates_and_handles_no_edges():
    edges = np.zeros((20, 30), dtype=bool)
    assert np.all(distance_map(edges, 7.5) == np.float32(7.5))
    edges[10, 0] = True
    d = distance_map(edges, 7.5)
    assert d.dtype == np.float32
    assert d[10, 5] == 5.0 and d[10, 29] == np.float32(7.5) and d[13, 4] == 5.0
    with pytest.raises(ValueError, match="positive"):
        truncated_distance(edges, 0.0)
