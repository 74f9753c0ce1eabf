"""The compiled exact distance transform against scipy's, bit for bit."""

import numpy as np
import pytest
from scipy import ndimage

from eetrack.observation.distance_transform import squared_distance_transform
from eetrack.observation.features import distance_map


@pytest.mark.parametrize("density", [0.0005, 0.01, 0.2, 0.7])
def test_squared_distances_equal_scipy_edt(density):
    rng = np.random.default_rng(int(density * 1e4))
    for _ in range(15):
        H, W = rng.integers(1, 90, 2)
        edges = rng.random((H, W)) < density
        edges[rng.integers(H), rng.integers(W)] = True  # at least one edge pixel
        d2 = squared_distance_transform(edges)
        assert d2.dtype == np.int64 and d2.shape == (H, W)
        assert np.all(d2[edges] == 0) and np.all(d2[~edges] > 0)
        ref = ndimage.distance_transform_edt(~edges)
        assert np.array_equal(np.sqrt(d2.astype(np.float64)), ref)


def test_single_edge_pixel_gives_squared_euclidean_distances():
    edges = np.zeros((7, 11), dtype=bool)
    edges[2, 8] = True
    ys, xs = np.mgrid[0:7, 0:11]
    assert np.array_equal(squared_distance_transform(edges), (xs - 8) ** 2 + (ys - 2) ** 2)


def test_distance_map_truncates_and_handles_no_edges():
    edges = np.zeros((20, 30), dtype=bool)
    assert np.all(distance_map(edges, 7.5) == np.float32(7.5))
    edges[10, 0] = True
    d = distance_map(edges, 7.5)
    assert d.dtype == np.float32
    assert d[10, 5] == 5.0 and d[10, 29] == np.float32(7.5) and d[13, 4] == 5.0
    with pytest.raises(ValueError, match="no edge pixel"):
        squared_distance_transform(np.zeros((3, 3), dtype=bool))
