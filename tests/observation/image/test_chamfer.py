"""Tests of the chamfer observation model (eqs. 3 and 4): kernel vs reference, edge cases."""

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from eetrack.geometry.body import (
    DOF_INDEX,
    N_DOF,
    PART_NAMES,
    BodyShape,
    forward_kinematics,
    pose_limits,
)
from eetrack.geometry.cameras import Camera
from eetrack.geometry.projection import (
    ContourTemplate,
    contour_points,
    default_template,
    label_image,
    project_parts,
)
from eetrack.observation.image.chamfer import (
    MIN_VISIBLE,
    chamfer_errors,
    log_likelihood,
    select_edge_points,
)
from eetrack.observation.image.chamfer_reference import chamfer_error_reference
from eetrack.observation.image.features import distance_map
from tests.poses import make_pose

SHAPE = BodyShape()
RADII = SHAPE.radii_array()
MAX_D = 25.0
NO_EDGES = [np.empty((0, 2))] * 3


OBSERVED = make_pose(l_shoulder_abduction=35, r_shoulder_abduction=30, l_elbow_flexion=30,
                     r_elbow_flexion=20, l_hip_abduction=12, r_hip_abduction=10,
                     l_knee_flexion=15, r_knee_flexion=5, root_yaw=10)


def ring_cameras(size=(640, 480), focal=550.0):
    """Three cameras 4 m around the subject, looking at the pelvis height."""
    return [Camera.look_at(f"c{i}", size, focal, [4 * np.cos(a), 4 * np.sin(a), 1.3],
                           [0.0, 0.0, 0.9]) for i, a in enumerate([0.2, 2.2, 4.1])]


def project(poses, cams):
    return project_parts(forward_kinematics(np.atleast_2d(poses), SHAPE), RADII, cams)


def rasterised_contour(pose, cams, template):
    """Edge maps (C, H, W) made of the rounded visible contour samples of ``pose``."""
    xy, visible = contour_points(project(pose, cams), template)
    w, h = cams[0].size
    edges = np.zeros((len(cams), h, w), dtype=bool)
    for c in range(len(cams)):
        q = np.round(xy[0, c][visible[0, c]]).astype(int)
        edges[c, q[:, 1], q[:, 0]] = True
    return edges


def rendered_edges(pose, cams, rng, clutter_lines=12):
    """Image edges: outlines of the label image of ``pose`` plus random straight clutter."""
    proj = project(pose, cams)
    w, h = cams[0].size
    edges = []
    for c in range(len(cams)):
        lab = label_image(proj, 0, c, (w, h))
        e = np.zeros((h, w), dtype=bool)
        e[:, 1:] |= lab[:, 1:] != lab[:, :-1]
        e[1:, :] |= lab[1:, :] != lab[:-1, :]
        clutter = np.zeros((h, w), np.uint8)
        for _ in range(clutter_lines):
            p0, p1 = rng.integers(0, [w, h], size=(2, 2))
            cv2.line(clutter, tuple(map(int, p0)), tuple(map(int, p1)), 255, 1)
        edges.append(e | (clutter > 0))
    return np.stack(edges)


def edge_points_for(edges, pose, cams, template, band=15.0, n=80):
    xy, visible = contour_points(project(pose, cams), template)
    return [select_edge_points(edges[c], xy[0, c][visible[0, c]], band, n)
            for c in range(len(cams))]


def test_kernel_agrees_with_reference():
    """30 particles x 3 cameras against the slow depth-buffer / EDT reference."""
    rng = np.random.default_rng(0)
    cams = ring_cameras(size=(200, 150), focal=165.0)
    template = default_template()
    near = OBSERVED.copy()
    near[6:] += rng.normal(scale=0.05, size=N_DOF - 6)
    near[:3] += rng.normal(scale=0.02, size=3)
    edges = rendered_edges(near, cams, rng)
    distance = np.stack([distance_map(e, MAX_D) for e in edges])
    edge_points = edge_points_for(edges, OBSERVED, cams, template)
    assert all(len(q) == 80 for q in edge_points)

    P = 30
    lo, hi = pose_limits()
    particles = np.repeat(OBSERVED[None], P, axis=0)
    particles[:, 6:] += rng.normal(scale=0.15, size=(P, N_DOF - 6))
    particles[:, :3] += rng.normal(scale=0.05, size=(P, 3))
    particles[:, 5] += rng.normal(scale=0.2, size=P)
    particles = np.clip(particles, lo, hi)
    proj = project(particles, cams)

    eps = chamfer_errors(proj, template, distance, edge_points, MAX_D)
    assert eps.shape == (P, 3)
    ref = np.array([[chamfer_error_reference(proj, template, p, c, distance[c], edge_points[c],
                                             MAX_D) for c in range(3)] for p in range(P)])
    diff = np.abs(eps - ref)
    assert diff.mean() < 0.5, diff.mean()
    assert diff.max() < 1.5, diff.max()
    # a meaningful comparison: errors vary over the particles and are not saturated
    assert np.all(eps < MAX_D) and np.ptp(eps) > 2.0


def test_eps_vanishes_at_the_true_pose_and_grows_with_displacement():
    cams = ring_cameras()
    template = default_template()
    edges = rasterised_contour(OBSERVED, cams, template)
    distance = np.stack([distance_map(e, MAX_D) for e in edges])
    edge_points = edge_points_for(edges, OBSERVED, cams, template, n=1000)
    # every rasterised edge pixel is near the predicted contour, so all are kept
    assert [len(q) for q in edge_points] == [int(e.sum()) for e in edges]

    totals = []
    direction = np.array([0.6, 0.8, 0.0])
    for shift in (0.0, 0.02, 0.05, 0.10):
        pose = OBSERVED.copy()
        pose[:3] += shift * direction
        eps = chamfer_errors(project(pose, cams), template, distance, edge_points, MAX_D)[0]
        if shift == 0.0:
            assert np.all(eps < 1.0), eps  # rounding of the samples to pixels only
        totals.append(eps.sum())
    assert np.all(np.diff(totals) > 0.5), totals


def test_first_term_is_small_for_a_dense_outline():
    """With a dense rasterised outline, the D^I . E^M term alone is below a pixel."""
    cams = ring_cameras()
    edges = rasterised_contour(OBSERVED, cams, default_template(4.0))
    distance = np.stack([distance_map(e, MAX_D) for e in edges])
    eps = chamfer_errors(project(OBSERVED, cams), default_template(), distance, NO_EDGES, MAX_D)
    assert np.all(eps < 1.0), eps


def test_log_likelihood_is_minus_sum_of_squares():
    rng = np.random.default_rng(1)
    eps = rng.uniform(0.0, 20.0, size=(7, 4))
    sigma = 3.5
    expected = np.array([-sum(e**2 for e in row) / sigma**2 for row in eps])
    np.testing.assert_allclose(log_likelihood(eps, sigma), expected, rtol=1e-12)
    assert log_likelihood(np.zeros((2, 3)), 1.0).tolist() == [0.0, 0.0]


def test_parts_mask_restricts_the_contour():
    rng = np.random.default_rng(2)
    cams = ring_cameras()
    template = default_template()
    near = OBSERVED.copy()
    near[6:] += rng.normal(scale=0.05, size=N_DOF - 6)
    edges = rendered_edges(near, cams, rng)
    distance = np.stack([distance_map(e, MAX_D) for e in edges])
    s = PART_NAMES.index("l_forearm")
    mask = np.zeros(len(PART_NAMES), dtype=bool)
    mask[s] = True
    # image edges near the predicted forearm (the limb edge energy d_c)
    xy, visible = contour_points(project(OBSERVED, cams), template)
    limb = visible[0] & (template.part == s)
    edge_points = [select_edge_points(edges[c], xy[0, c][limb[c]], 10.0, 40) for c in range(3)]
    assert all(len(q) > 10 for q in edge_points)

    base = OBSERVED.copy()
    other = base.copy()  # move the right leg: cannot occlude the left forearm from these views
    other[DOF_INDEX["r_knee_flexion"]] += 0.6
    other[DOF_INDEX["r_hip_flexion"]] += 0.4
    mine = base.copy()
    mine[DOF_INDEX["l_elbow_flexion"]] += 0.5
    proj = project(np.stack([base, other, mine]), cams)
    masked = chamfer_errors(proj, template, distance, edge_points, MAX_D, parts=mask)
    full = chamfer_errors(proj, template, distance, edge_points, MAX_D)
    np.testing.assert_array_equal(masked[1], masked[0])  # other parts do not matter
    assert np.all(np.abs(full[1] - full[0]) > 1e-3)  # ... but they matter to the full contour
    assert np.all(np.abs(masked[2] - masked[0]) > 0.1)  # the selected part does
    # equal to a template made of that part's samples only (occlusion by the others still on)
    keep = template.part == s
    sub = ContourTemplate(template.part[keep], template.kind[keep], template.param[keep])
    np.testing.assert_allclose(chamfer_errors(proj, sub, distance, edge_points, MAX_D), masked,
                               atol=1e-9)


def test_occluded_part_counts_as_not_seen():
    """A limb hidden behind the torso has no visible samples: 2 * max_distance."""
    pose = make_pose(l_shoulder_abduction=100, r_shoulder_abduction=10)
    cam = Camera.look_at("left_side", (640, 480), 600.0, [0.0, 4.0, 1.0], [0.0, 0.0, 1.0])
    distance = np.zeros((1, 480, 640), np.float32)
    mask = np.zeros(len(PART_NAMES), dtype=bool)
    mask[PART_NAMES.index("r_forearm")] = True
    eps = chamfer_errors(project(pose, [cam]), default_template(), distance, [np.empty((0, 2))],
                         MAX_D, parts=mask)
    assert eps[0, 0] == 2 * MAX_D
    mask[:] = False
    mask[PART_NAMES.index("l_thigh")] = True  # the near thigh is seen: eps = D^I = 0
    eps = chamfer_errors(project(pose, [cam]), default_template(), distance, [np.empty((0, 2))],
                         MAX_D, parts=mask)
    assert eps[0, 0] == 0.0
    assert MIN_VISIBLE > 1


def test_pose_behind_a_camera_gives_twice_max_distance():
    cams = ring_cameras()
    # camera 0 is at about (3.9, 0.8, 1.3) looking at the origin: put the subject behind it
    behind = OBSERVED.copy()
    behind[:2] = 2.0 * cams[0].centre[:2]
    proj = project(np.stack([OBSERVED, behind]), cams)
    assert np.all(proj.depth[1, 0] < 0)
    distance = np.zeros((3, 480, 640), np.float32)
    eps = chamfer_errors(proj, default_template(), distance, NO_EDGES, MAX_D)
    assert eps[1, 0] == 2 * MAX_D
    np.testing.assert_array_equal(eps[0], 0.0)  # D^I = 0 everywhere: no error when seen


def test_select_edge_points_keeps_band_and_count():
    rng = np.random.default_rng(3)
    h, w = 120, 160
    edges = rng.random((h, w)) < 0.08
    contour = np.column_stack([np.linspace(30, 130, 40), np.linspace(40, 80, 40)])
    band = 6.0
    ys, xs = np.nonzero(edges)
    all_pts = np.column_stack([xs, ys]).astype(float)
    d, _ = cKDTree(contour).query(all_pts)
    n_near = int(np.sum(d < band))
    assert 30 < n_near < edges.sum() / 2  # the band is a strict subset

    for n in (10, n_near, 10 * n_near):
        q = select_edge_points(edges, contour, band, n)
        assert q.shape == (min(n, n_near), 2) and q.dtype == np.float64
        assert np.all(edges[q[:, 1].astype(int), q[:, 0].astype(int)])  # edge pixels only
        dq, _ = cKDTree(contour).query(q)
        assert np.all(dq <= band)
        assert len(np.unique(q, axis=0)) == len(q)  # no duplicates
    # all near edges when n is large enough
    q = select_edge_points(edges, contour, band, 10 * n_near)
    np.testing.assert_array_equal(np.sort(q, axis=0), np.sort(all_pts[d < band], axis=0))
    # subsampling spreads the points over the band, not just its first rows
    few = select_edge_points(edges, contour, band, 10)
    assert np.ptp(few[:, 1]) > 0.5 * np.ptp(all_pts[d < band][:, 1])


def _near_by_kd_tree(edges, contour, band):
    """The edge pixels closer than ``band`` to a contour sample, by a k-d tree (row-major)."""
    ys, xs = np.nonzero(edges)
    pts = np.column_stack([xs, ys]).astype(np.float64)
    d, _ = cKDTree(contour).query(pts, distance_upper_bound=band)
    return pts[np.isfinite(d)]


@pytest.mark.parametrize("seed", range(6))
def test_select_edge_points_equal_kd_tree_selection(seed):
    # the compiled disc marking against a k-d tree query, also for samples on the pixel grid
    # (pixels at exactly band_px are then not near) and samples near or outside the border
    rng = np.random.default_rng(seed)
    h, w = rng.integers(20, 140, 2)
    edges = rng.random((h, w)) < rng.choice([0.02, 0.3, 0.9])
    contour = rng.uniform(-10, [w + 10, h + 10], (rng.integers(1, 60), 2))
    if seed % 2:
        contour = np.round(contour)
    for band in (0.5, 3.0, 5.0, 12.5):
        ref = _near_by_kd_tree(edges, contour, band)
        got = select_edge_points(edges, contour, band, 10 ** 6)
        np.testing.assert_array_equal(got, ref)
        n = max(len(ref) // 3, 1)
        sub = select_edge_points(edges, contour, band, n)
        assert len(sub) == min(n, len(ref))
        if len(ref) > n:
            np.testing.assert_array_equal(sub, ref[np.linspace(0, len(ref) - 1, n).round()
                                                   .astype(int)])


@pytest.mark.parametrize("empty", ["edges", "contour"])
def test_select_edge_points_empty(empty):
    edges = np.zeros((20, 20), bool) if empty == "edges" else np.ones((20, 20), bool)
    contour = np.empty((0, 2)) if empty == "contour" else np.array([[5.0, 5.0]])
    q = select_edge_points(edges, contour, 5.0, 10)
    assert q.shape == (0, 2)
