"""A slow, independent reference of the chamfer error of eq. (4), for the tests.

:func:`chamfer_error_reference` computes what
:func:`eetrack.observation.image.chamfer.chamfer_errors` computes for one particle in one camera,
with nothing of its kernel: visibility from per-pixel depth buffers of the other parts, the model
edge map rasterised from the visible contour samples, and scipy's exact Euclidean distance
transform of it.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from eetrack.geometry.part_table import TABLE_SIZE, contour_point, part_table
from eetrack.geometry.projection import ContourTemplate, ProjectedParts
from eetrack.observation.image.chamfer import MIN_VISIBLE

__all__ = ["chamfer_error_reference"]


def _front_depth_image(proj: ProjectedParts, p: int, c: int, exclude: int,
                       shape: tuple[int, int]) -> np.ndarray:
    """Per-pixel front-surface depth of all parts but ``exclude`` (numpy, no shared kernel)."""
    H, W = shape
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    zbuf = np.full((H, W), np.inf)
    for j in range(proj.radius_m.shape[0]):
        if j == exclude:
            continue
        (x0, y0), (x1, y1) = proj.centres[p, c, j]
        rho, z, rm = proj.radius_px[p, c, j], proj.depth[p, c, j], proj.radius_m[j]
        axis = np.array([x1 - x0, y1 - y0])
        length2 = max(axis @ axis, 1e-18)
        t = np.clip(((xs - x0) * axis[0] + (ys - y0) * axis[1]) / length2, 0.0, 1.0)
        dx, dy = xs - (x0 + t * axis[0]), ys - (y0 + t * axis[1])
        r = rho[0] + t * (rho[1] - rho[0])
        d2 = dx * dx + dy * dy
        inside = d2 < r * r
        bulge = np.sqrt(np.clip(1.0 - d2 / np.maximum(r * r, 1e-12), 0.0, 1.0))
        front = z[0] + t * (z[1] - z[0]) - bulge * (rm[0] + t * (rm[1] - rm[0]))
        zbuf = np.where(inside & (front < zbuf), front, zbuf)
    return zbuf


def chamfer_error_reference(proj: ProjectedParts, template: ContourTemplate, p: int, c: int,
                            distance: np.ndarray, edge_points: np.ndarray,
                            max_distance_px: float,
                            edge_max_distance_px: float | None = None) -> float:
    """Slow reference of :func:`chamfer_errors` for one particle ``p`` in camera ``c``.

    Visibility comes from per-pixel depth buffers of the other parts, the model edge map
    E^M is rasterised from the visible contour samples and the lines joining consecutive ones,
    and D^M is scipy's exact Euclidean distance transform of it.

    Parameters
    ----------
    distance : ndarray of shape (H, W)
        D^I of camera ``c``.
    edge_points : ndarray of shape (M, 2)
    """
    H, W = distance.shape
    zbufs = {}
    lookups, model_edges = [], np.zeros((H, W), dtype=np.uint8)
    follows, previous = template.follows, None
    table = np.empty((proj.radius_m.shape[0], TABLE_SIZE))
    part_table(proj.centres[p, c], proj.radius_px[p, c], proj.depth[p, c], proj.radius_m, table)
    for k in range(template.n_points):
        s = template.part[k]
        x, y, z, _ = contour_point(table, s, template.kind[k], template.param[k],
                                   *template.trig[:, k])
        if not (0 <= x <= W - 1 and 0 <= y <= H - 1):
            previous = None
            continue
        if s not in zbufs:
            zbufs[s] = _front_depth_image(proj, p, c, s, (H, W))
        if zbufs[s][round(y), round(x)] < z:
            previous = None
            continue
        lookups.append(ndimage.map_coordinates(distance, [[y], [x]], order=1)[0])
        here = (round(x), round(y))
        model_edges[here[1], here[0]] = 1
        if follows[k] and previous is not None:  # the outline between consecutive samples
            cv2.line(model_edges, previous, here, 1)
        previous = here
    if len(lookups) < MIN_VISIBLE:
        return 2.0 * max_distance_px
    eps = float(np.mean(np.minimum(lookups, max_distance_px)))
    if len(edge_points):
        dm = ndimage.distance_transform_edt(model_edges == 0)
        q = np.round(edge_points).astype(int)
        eps += float(np.mean(np.minimum(dm[q[:, 1], q[:, 0]],
                                        edge_max_distance_px or max_distance_px)))
    return eps
