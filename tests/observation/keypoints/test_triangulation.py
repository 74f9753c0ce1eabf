"""Tests of multi-view triangulation: points, outlying views, left/right swaps, people."""

import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.observation.keypoints.people import select_person, triangulate_sequence
from eetrack.observation.keypoints.triangulation import (
    SWAPS,
    length_sigma,
    triangulate_joints,
    triangulate_points,
)
from tests.poses import make_pose

DIST = np.array([-0.21, 0.07, 0.0012, -0.0009, -0.012])
TARGET = np.array([0.0, 0.0, 1.5])
SIZE = (2048, 1536)
J = {name: i for i, name in enumerate(JOINT_NAMES)}


def ring(n=4, dist=None, radius=6.0) -> list[Camera]:
    """n cameras on a circle around the origin, 2.2 m high, looking at (0, 0, 1.5)."""
    azimuths = np.pi / 4 + 2 * np.pi * np.arange(n) / n
    return [Camera.look_at(f"cam{k}", SIZE, 1600.0,
                           (radius * np.cos(a), radius * np.sin(a), 2.2), TARGET, dist=dist)
            for k, a in enumerate(azimuths)]


def observe(points, cameras, rng, noise_px=1.0):
    """(C, ..., 2) noisy projections and (C, ...) confidences in [0.6, 1]."""
    xy = np.stack([cam.project(points) for cam in cameras])
    xy = xy + rng.normal(scale=noise_px, size=xy.shape)
    return xy, rng.uniform(0.6, 1.0, size=xy.shape[:-1])


def skeleton(x=0.0, y=0.0, yaw_deg=0.0, **angles) -> np.ndarray:
    """(15, 3) joints of the reference body at (x, y) with heading yaw and joint angles (deg)."""
    pose = make_pose(**angles)
    pose[0], pose[1], pose[5] = x, y, np.deg2rad(yaw_deg)
    return forward_kinematics(pose, BodyShape())


POSE = dict(l_shoulder_flexion=40, r_shoulder_abduction=30, l_elbow_flexion=50,
            r_hip_flexion=30, r_knee_flexion=40, l_hip_abduction=10)


# ---------------------------------------------------------------------------- points
@pytest.mark.parametrize("azimuths_deg", [(0.0, 150.0), (0.0, 90.0), (0.0, 90.0, 180.0, 270.0)])
def test_length_sigma_is_the_spread_of_triangulated_lengths(azimuths_deg):
    """The first-order spread against the spread of 400 triangulations of 1 px noisy views."""
    cameras = [Camera.look_at(f"c{k}", (640, 480), 760.0,
                              (4.5 * np.cos(np.radians(a)), 4.5 * np.sin(np.radians(a)), 1.2),
                              (0.0, 0.0, 1.0)) for k, a in enumerate(azimuths_deg)]
    ends = np.array([[-0.1, 0.0, 1.0], [0.1, 0.05, 1.05],  # about along the first camera's ray
                     [0.0, 0.0, 1.4], [0.05, 0.0, 0.9]])  # upright
    rng = np.random.default_rng(3)
    lengths = []
    for _ in range(400):
        xy, _ = observe(ends, cameras, rng)
        tri = triangulate_points(xy, np.ones(xy.shape[:2]), cameras, max_error_px=1e9)
        lengths.append(np.linalg.norm(tri.points[[0, 2]] - tri.points[[1, 3]], axis=-1))
    sigma = length_sigma(ends[[0, 2]], ends[[1, 3]], cameras)
    np.testing.assert_allclose(np.std(lengths, axis=0), sigma, rtol=0.15)
    if azimuths_deg == (0.0, 150.0):  # facing each other: along their rays, 3x worse
        assert sigma[0] > 3 * sigma[1]


@pytest.mark.parametrize("dist", [None, DIST])
def test_points_in_a_cube_are_recovered(dist):
    rng = np.random.default_rng(0)
    X = rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 3.0], size=(300, 3))
    cameras = ring(dist=dist)
    xy, conf = observe(X, cameras, rng)
    tri = triangulate_points(xy, conf, cameras)
    assert tri.points.shape == (300, 3) and tri.used.shape == (4, 300)
    assert tri.used.all() and np.all(tri.n_views == 4)
    error_mm = 1000 * np.linalg.norm(tri.points - X, axis=1)
    assert np.median(error_mm) < 4.0 and error_mm.max() < 15.0
    assert np.all(tri.error_px < 3.0)


def test_an_outlying_view_is_dropped():
    rng = np.random.default_rng(1)
    X = rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 3.0], size=(200, 3))
    cameras = ring(dist=DIST)
    xy, conf = observe(X, cameras, rng)
    angle = rng.uniform(0, 2 * np.pi, 200)
    xy[2] += 80.0 * np.column_stack([np.cos(angle), np.sin(angle)])
    tri = triangulate_points(xy, conf, cameras)
    assert not tri.used[2].any()
    assert tri.used[[0, 1, 3]].all() and np.all(tri.n_views == 3)
    assert np.all(1000 * np.linalg.norm(tri.points - X, axis=1) < 20.0)
    assert np.all(tri.error_px < 4.0)


def test_two_outlying_views_of_five_are_dropped():
    """Two outliers mislead a one-at-a-time drop; the combinations of two dropped views do not."""
    rng = np.random.default_rng(13)
    X = rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 3.0], size=(200, 3))
    cameras = ring(5, dist=DIST)
    xy, conf = observe(X, cameras, rng)
    for c in (1, 3):
        angle = rng.uniform(0, 2 * np.pi, 200)
        xy[c] += 60.0 * np.column_stack([np.cos(angle), np.sin(angle)])
    tri = triangulate_points(xy, conf, cameras)
    assert not tri.used[[1, 3]].any() and tri.used[[0, 2, 4]].all()
    assert np.all(1000 * np.linalg.norm(tri.points - X, axis=1) < 15.0)


def test_an_outlier_with_a_strict_view_count_is_rejected():
    rng = np.random.default_rng(2)
    X = rng.uniform([-1.0, -1.0, 0.5], [1.0, 1.0, 2.5], size=(20, 3))
    cameras = ring()
    xy, conf = observe(X, cameras, rng)
    xy[0] += 80.0
    tri = triangulate_points(xy, conf, cameras, min_views=4)
    assert np.all(np.isnan(tri.points)) and not tri.used.any()
    assert np.all(np.isnan(tri.error_px)) and np.all(tri.n_views == 0)


def test_points_seen_by_one_confident_view_are_nan():
    rng = np.random.default_rng(3)
    X = rng.uniform([-1.0, -1.0, 0.5], [1.0, 1.0, 2.5], size=(30, 3))
    cameras = ring()
    xy, conf = observe(X, cameras, rng)
    conf[1:, :10] = 0.1                  # 0-9: one confident view
    xy[1:, 10:20] = np.nan               # 10-19: one detection
    conf[2:, 20:] = 0.0                  # 20-29: two confident views
    tri = triangulate_points(xy, conf, cameras)
    assert np.all(np.isnan(tri.points[:20])) and not tri.used[:, :20].any()
    assert np.all(tri.n_views[:20] == 0) and np.all(np.isnan(tri.error_px[:20]))
    assert np.all(tri.n_views[20:] == 2) and tri.used[:2, 20:].all()
    assert np.all(1000 * np.linalg.norm(tri.points[20:] - X[20:], axis=1) < 25.0)


def test_a_point_behind_a_camera():
    """A detection in a camera the point is behind fits the DLT exactly, but is not used."""
    cameras = ring()
    behind = cameras[0].centre + 0.5 * (cameras[0].centre - TARGET)
    X = np.array([behind, [0.2, -0.3, 1.2]])
    xy = np.stack([cam.project(X) for cam in cameras])
    depth = np.stack([cam.project(X, return_depth=True)[1] for cam in cameras])
    assert depth[0, 0] < 0 and np.all(depth[1:, 0] > 0)
    tri = triangulate_points(xy, np.ones((4, 2)), cameras)
    assert not tri.used[0, 0] and tri.used[1:, 0].all() and tri.used[:, 1].all()
    np.testing.assert_allclose(tri.points, X, atol=1e-6)
    pair = triangulate_points(xy[[0, 2]], np.ones((2, 2)), [cameras[0], cameras[2]])
    assert np.all(np.isnan(pair.points[0])) and not pair.used[:, 0].any()
    np.testing.assert_allclose(pair.points[1], X[1], atol=1e-6)


def test_confidence_weights_the_solution():
    """With views that disagree, the triangulation leans to the confident one."""
    cameras = ring()
    X = np.array([[0.3, 0.1, 1.4]])
    xy = np.stack([cam.project(X) for cam in cameras])
    xy[0] += 6.0                          # under the rejection threshold
    low = triangulate_points(xy, np.array([[0.3], [1.0], [1.0], [1.0]]), cameras)
    high = triangulate_points(xy, np.array([[1.0], [0.3], [0.3], [0.3]]), cameras)
    err_low = np.linalg.norm(cameras[0].project(low.points) - xy[0])
    err_high = np.linalg.norm(cameras[0].project(high.points) - xy[0])
    assert err_high < err_low


def test_bad_shapes_are_refused():
    cameras = ring(2)
    with pytest.raises(ValueError, match="cameras"):
        triangulate_points(np.zeros((3, 5, 2)), np.ones((3, 5)), cameras)
    with pytest.raises(ValueError, match="shape of confidence"):
        triangulate_points(np.zeros((2, 5, 2)), np.ones((2, 4)), cameras)
    with pytest.raises(ValueError, match="min_views"):
        triangulate_points(np.zeros((2, 5, 2)), np.ones((2, 5)), cameras, min_views=1)


# ---------------------------------------------------------------------------- joints and swaps
def test_swap_permutations():
    names = np.array(JOINT_NAMES)
    assert list(names[SWAPS["arms"]][2:8]) == ["r_shoulder", "r_elbow", "r_wrist",
                                               "l_shoulder", "l_elbow", "l_wrist"]
    assert list(names[SWAPS["legs"]][8:14]) == ["r_hip", "r_knee", "r_ankle",
                                                "l_hip", "l_knee", "l_ankle"]
    unchanged = [J["pelvis"], J["thorax"], J["head"]]
    assert all(SWAPS[k][j] == j for k in SWAPS for j in unchanged)
    np.testing.assert_array_equal(SWAPS["all"], SWAPS["arms"][SWAPS["legs"]])


def test_clean_joints_are_not_swapped():
    rng = np.random.default_rng(4)
    truth = skeleton(**POSE)
    cameras = ring(dist=DIST)
    xy, conf = observe(truth, cameras, rng)
    tri = triangulate_joints(xy, conf, cameras)
    assert tri.swapped == []
    assert tri.points.shape == (15, 3) and tri.used.all()
    assert np.all(1000 * np.linalg.norm(tri.points - truth, axis=1) < 10.0)


@pytest.mark.parametrize(("n_cameras", "swaps", "yaw_deg"), [
    (4, {2: "all"}, 0.0),
    (4, {1: "legs", 3: "arms"}, 20.0),
    (4, {0: "arms"}, -70.0),
    (5, {0: "all", 3: "legs"}, 110.0),     # the legs swapped in two of five views
])
def test_swapped_labels_are_corrected(n_cameras, swaps, yaw_deg):
    rng = np.random.default_rng(5)
    truth = skeleton(0.1, -0.2, yaw_deg, **POSE)
    cameras = ring(n_cameras, dist=DIST)
    xy, conf = observe(truth, cameras, rng)
    for c, kind in swaps.items():
        xy[c], conf[c] = xy[c, SWAPS[kind]], conf[c, SWAPS[kind]]
    unchecked = triangulate_points(xy, conf, cameras)
    assert not unchecked.used.all()       # the swapped views were outliers
    tri = triangulate_joints(xy, conf, cameras)
    assert tri.swapped == sorted(swaps.items())
    assert tri.used.all()
    assert np.all(1000 * np.linalg.norm(tri.points - truth, axis=1) < 10.0)


def test_joints_need_fifteen():
    with pytest.raises(ValueError, match="15"):
        triangulate_joints(np.zeros((2, 14, 2)), np.ones((2, 14)), ring(2))


# ---------------------------------------------------------------------------- people
SUBJECT = skeleton(-0.8, 0.0, 30.0, **POSE)
OTHER = skeleton(0.8, 0.0, 200.0, l_knee_flexion=30, r_shoulder_flexion=60)


def crowd(rng, cameras, people, seen=None, order=None):
    """(C, M, J, 2) detections of ``people`` plus a garbage candidate, shuffled per view.

    Returns the detections and ``order`` (C, M): the index of every person (and of the garbage,
    last) in every view (random unless given). ``seen[p]`` lists the views person p is detected
    in (default: all).
    """
    C, M = len(cameras), len(people) + 1
    xy = np.full((C, M, 15, 2), np.nan)
    conf = np.zeros((C, M, 15))
    if order is None:
        order = np.stack([rng.permutation(M) for _ in range(C)])
    for p, joints in enumerate(people):
        pxy, pconf = observe(joints, cameras, rng)
        views = range(C) if seen is None else seen[p]
        for c in views:
            xy[c, order[c, p]], conf[c, order[c, p]] = pxy[c], pconf[c]
    for c in range(C):
        xy[c, order[c, -1]] = rng.uniform([0, 0], SIZE, size=(15, 2))
        conf[c, order[c, -1]] = rng.uniform(0.5, 1.0, 15)
    return xy, conf, order


def test_first_frame_picks_one_person_consistently():
    rng = np.random.default_rng(6)
    cameras = ring(dist=DIST)
    xy, conf, order = crowd(rng, cameras, [SUBJECT, OTHER])
    sel = select_person(xy, conf, cameras)
    assert sel.person.shape == (4,) and np.all(sel.person >= 0)
    who = [int(np.flatnonzero(order[c] == sel.person[c])[0]) for c in range(4)]
    assert len(set(who)) == 1 and who[0] in (0, 1)
    truth = (SUBJECT, OTHER)[who[0]]
    np.testing.assert_array_equal(sel.xy, xy[np.arange(4), sel.person])
    tri = triangulate_joints(sel.xy, sel.confidence, cameras)
    assert np.all(1000 * np.linalg.norm(tri.points - truth, axis=1) < 10.0)


def test_first_frame_prefers_the_person_seen_by_more_views():
    rng = np.random.default_rng(7)
    cameras = ring(dist=DIST)
    xy, conf, order = crowd(rng, cameras, [SUBJECT, OTHER], seen=[range(4), (1, 2)])
    sel = select_person(xy, conf, cameras)
    np.testing.assert_array_equal(sel.person, order[:, 0])


@pytest.mark.parametrize("target", [0, 1])
def test_a_reference_picks_the_person_near_it(target):
    rng = np.random.default_rng(8)
    cameras = ring(dist=DIST)
    xy, conf, order = crowd(rng, cameras, [SUBJECT, OTHER])
    previous = (SUBJECT, OTHER)[target] + np.array([0.04, -0.03, 0.0])  # moved since
    sel = select_person(xy, conf, cameras, reference=previous)
    np.testing.assert_array_equal(sel.person, order[:, target])


def test_a_view_without_the_referenced_person_gets_none():
    rng = np.random.default_rng(9)
    cameras = ring(dist=DIST)
    xy, conf, order = crowd(rng, cameras, [SUBJECT, OTHER], seen=[(0, 1, 3), range(4)])
    reference = SUBJECT.copy()
    reference[J["head"]] = np.nan          # unknown joints are ignored
    sel = select_person(xy, conf, cameras, reference=reference)
    assert sel.person[2] == -1
    np.testing.assert_array_equal(sel.person[[0, 1, 3]], order[[0, 1, 3], 0])
    assert np.all(np.isnan(sel.xy[2])) and np.all(sel.confidence[2] == 0)


def test_no_consistent_people_gives_none():
    rng = np.random.default_rng(10)
    cameras = ring()
    xy = rng.uniform([0, 0], SIZE, size=(4, 2, 15, 2))
    sel = select_person(xy, np.ones((4, 2, 15)), cameras)
    np.testing.assert_array_equal(sel.person, -1)
    assert np.all(np.isnan(sel.xy))


# ---------------------------------------------------------------------------- sequences
def test_sequence_of_a_walking_subject():
    rng = np.random.default_rng(11)
    cameras = ring(dist=DIST)
    T = 12
    phase = np.linspace(0, 2 * np.pi, T)
    truth = np.stack([skeleton(-0.6 + 0.1 * t, 0.0, 0.0,
                               l_hip_flexion=25 * np.sin(phase[t]),
                               r_hip_flexion=-25 * np.sin(phase[t]),
                               l_knee_flexion=20 + 20 * np.cos(phase[t]),
                               r_shoulder_flexion=20 * np.sin(phase[t]),
                               l_elbow_flexion=30)
                      for t in range(T)])
    other = skeleton(0.0, 2.2, 90.0)
    order = np.stack([rng.permutation(3) for _ in range(4)])
    xy = np.full((T, 4, 3, 15, 2), np.nan)
    conf = np.zeros((T, 4, 3, 15))
    for t in range(T):
        xy[t], conf[t], _ = crowd(rng, cameras, [truth[t], other], seen=[range(4), (2, 3)],
                                  order=order)
    missing = [4, 5, 6]
    xy[missing, 3, order[3, 0]] = np.nan
    conf[missing, 3, order[3, 0]] = 0.0
    xy[9, 1, order[1, 0]] = xy[9, 1, order[1, 0], SWAPS["legs"]]  # corrected, not dropped
    seq = triangulate_sequence(xy, conf, cameras)
    assert seq.joints.shape == (T, 15, 3) and seq.person.shape == (T, 4)
    expected = np.tile(order[:, 0], (T, 1))
    expected[missing, 3] = -1
    np.testing.assert_array_equal(seq.person, expected)
    assert np.all(seq.n_views[missing] == 3)
    assert np.all(np.delete(seq.n_views, missing, axis=0) == 4)
    assert np.all(1000 * np.linalg.norm(seq.joints - truth, axis=-1) < 15.0)
    assert np.all(seq.error_px < 5.0)


def test_sequence_reseeds_after_a_lost_frame():
    rng = np.random.default_rng(12)
    cameras = ring()
    truth = np.stack([skeleton(0.05 * t, 0.0, 0.0) for t in range(4)])
    xy, conf = observe(truth, cameras, rng)                 # (C, T, J, 2)
    xy, conf = xy.transpose(1, 0, 2, 3)[:, :, None], conf.transpose(1, 0, 2)[:, :, None]
    conf[1, 1:] = 0.0                                       # frame 1: one view only
    seq = triangulate_sequence(xy, conf, cameras)
    assert np.all(np.isnan(seq.joints[1])) and np.all(seq.n_views[1] == 0)
    np.testing.assert_array_equal(seq.person[1], -1)
    for t in (0, 2, 3):
        assert np.all(1000 * np.linalg.norm(seq.joints[t] - truth[t], axis=-1) < 15.0)
    np.testing.assert_array_equal(seq.person[[0, 2, 3]], 0)


def test_least_singular_vectors_match_lapack():
    # the Jacobi least eigenvector against LAPACK's eigh: random, exactly rank-deficient and
    # badly scaled DLT-like systems
    from eetrack.fixed_order import least_singular_vectors

    rng = np.random.default_rng(5)
    A = rng.normal(size=(600, 8, 4))
    A[:200, :, 3] = A[:200, :, :3] @ rng.normal(size=3)  # a null vector exists
    A[200:400] *= np.array([1e3, 1.0, 1e-3, 1.0])
    h = least_singular_vectors(A)
    ref = np.linalg.eigh(np.swapaxes(A, 1, 2) @ A)[1][:, :, 0]
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.abs(np.sum(h * ref, axis=1)), 1.0, atol=1e-12)
    residual = np.linalg.norm(np.einsum("nij,nj->ni", A, h), axis=1)
    best = np.linalg.norm(np.einsum("nij,nj->ni", A, ref), axis=1)
    assert np.all(residual <= best + 1e-12) and residual[:200].max() < 1e-12
    big = np.argmax(np.abs(h), axis=1)
    assert np.all(h[np.arange(len(h)), big] > 0)  # the documented sign
