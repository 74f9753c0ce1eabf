"""Tests of cone projection, contour sampling, self-occlusion and label images."""

import numpy as np
import pytest

from eetrack.geometry.body import N_DOF, PART_JOINTS, PART_NAMES, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.part_table import TABLE_SIZE, front_depth_at, part_table, point_hidden
from eetrack.geometry.projection import (
    NEAR_M,
    ContourTemplate,
    contour_points,
    default_template,
    label_image,
    part_ends,
    project_parts,
)
from tests.poses import make_pose

SHAPE = BodyShape()
RADII = SHAPE.radii_array()
SIZE = (640, 480)
TARGET = (0.0, 0.0, 1.0)


#: arms and legs spread, elbows and knees bent, so that every part is seen on its own
SPREAD = make_pose(l_shoulder_abduction=35, r_shoulder_abduction=30, l_elbow_flexion=30,
                   r_elbow_flexion=20, l_hip_abduction=12, r_hip_abduction=10,
                   l_knee_flexion=15, r_knee_flexion=5, root_yaw=10)


def front_camera(distance=4.0, size=SIZE, focal=600.0):
    return Camera.look_at("front", size, focal, [distance, 0.3, 1.1], TARGET)


def project(poses, cameras):
    joints = forward_kinematics(np.atleast_2d(poses), SHAPE)
    return project_parts(joints, RADII, cameras)


def outward_normals(proj, template, p, c):
    """Unit outward normal of the outline at every template sample (independent of the kernel)."""
    ends = proj.centres[p, c, template.part]  # (N, 2, 2)
    u = ends[:, 1] - ends[:, 0]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    n = np.column_stack([-u[:, 1], u[:, 0]])
    side = np.where(template.kind == 0, 1.0, -1.0)[:, None]
    out = side * n
    cap = template.kind == 2
    a = template.param[cap, None]
    out[cap] = np.cos(a) * n[cap] + np.sin(a) * u[cap]
    return out


def test_project_parts_shapes_and_radii():
    cams = [front_camera(), Camera.look_at("side", SIZE, 500.0, [0.5, 5.0, 1.2], TARGET)]
    poses = np.stack([SPREAD, make_pose()])
    proj = project(poses, cams)
    S = len(PART_NAMES)
    assert proj.centres.shape == (2, 2, S, 2, 2)
    assert proj.radius_px.shape == proj.depth.shape == (2, 2, S, 2)
    joints = forward_kinematics(poses, SHAPE)
    ends = part_ends(joints, RADII)
    # limbs run joint to joint; the torso and the head's top are pulled in by their radius
    limbs = [i for i, name in enumerate(PART_NAMES) if name not in ("torso", "head")]
    np.testing.assert_allclose(ends[:, limbs], joints[:, PART_JOINTS[limbs]], atol=1e-12)
    head = PART_NAMES.index("head")
    top = joints[:, PART_JOINTS[head, 1]]
    np.testing.assert_allclose(np.linalg.norm(top - ends[:, head, 1], axis=-1), RADII[head, 1])
    for c, cam in enumerate(cams):
        pix, z = cam.project(ends, return_depth=True)
        np.testing.assert_allclose(proj.centres[:, c], pix, atol=1e-12)
        np.testing.assert_allclose(proj.depth[:, c], z, atol=1e-12)
        np.testing.assert_allclose(proj.radius_px[:, c], cam.focal_px * RADII / z, rtol=1e-12)


def test_default_template_counts():
    tpl = default_template()
    assert 120 <= tpl.n_points <= 200
    assert set(np.unique(tpl.part)) == set(range(len(PART_NAMES)))
    dense = default_template(2.0)
    assert dense.n_points > 1.8 * tpl.n_points
    # caps only on the torso and the head
    assert set(tpl.part[tpl.kind == 2]) == {PART_NAMES.index("torso"), PART_NAMES.index("head")}
    assert np.all((tpl.param[tpl.kind < 2] > 0) & (tpl.param[tpl.kind < 2] < 1))


def test_contour_samples_lie_on_the_part_boundary():
    """Just inside each sample (1 px) is the part, 2 px outside along the normal is not."""
    cam = front_camera()
    proj = project(SPREAD, [cam])
    tpl = default_template()
    xy, _ = contour_points(proj, tpl)
    xy = xy[0, 0]
    assert np.all(cam.in_image(xy, margin=5))
    normals = outward_normals(proj, tpl, 0, 0)
    checked = 0
    for s, name in enumerate(PART_NAMES):
        region = label_image(proj, 0, 0, SIZE, only=s)
        assert set(np.unique(region)) == {-1, s}
        for k in np.nonzero(tpl.part == s)[0]:
            inside = np.round(xy[k] - 1.0 * normals[k]).astype(int)
            outside = np.round(xy[k] + 2.0 * normals[k]).astype(int)
            assert region[inside[1], inside[0]] == s, f"{name} sample {k}: inside pixel is not {s}"
            assert region[outside[1], outside[0]] == -1, f"{name} sample {k}: outside is part"
            checked += 1
    assert checked == tpl.n_points


#: right arm hanging (slightly abducted) beside the body, left arm raised out of the way
ARM_POSE = make_pose(l_shoulder_abduction=100, r_shoulder_abduction=10)


def side_cameras():
    # the subject's left (+y) and right (-y) sides; the right forearm is at y < 0
    return [Camera.look_at("left_side", SIZE, 600.0, [0.0, 4.0, 1.0], TARGET),
            Camera.look_at("right_side", SIZE, 600.0, [0.0, -4.0, 1.0], TARGET)]


def test_forearm_behind_torso_is_hidden_and_in_front_is_visible():
    cams = side_cameras()
    proj = project(ARM_POSE, cams)
    tpl = default_template()
    xy, visible = contour_points(proj, tpl)
    s, torso = PART_NAMES.index("r_forearm"), PART_NAMES.index("torso")
    mine = tpl.part == s
    # seen from the left side, the torso is between the camera and the right forearm
    assert not visible[0, 0, mine].any()
    # and the torso alone hides every sample inside its outline: a two-part model
    pair = [torso, s]
    checked = 0
    for c, expect_hidden in ((0, True), (1, False)):
        table = np.empty((2, TABLE_SIZE))
        part_table(proj.centres[0, c, pair], proj.radius_px[0, c, pair],
                   proj.depth[0, c, pair], proj.radius_m[pair], table)
        for k in np.nonzero(mine)[0]:
            inside = np.isfinite(front_depth_at(table, 0, xy[0, c, k, 0], xy[0, c, k, 1]))
            if not inside:
                continue
            z = np.interp(tpl.param[k], [0, 1], proj.depth[0, c, s])
            hidden = point_hidden(table, np.array([[1], [0]]), np.array([1, 1]), 1,
                                  xy[0, c, k, 0], xy[0, c, k, 1], z)
            assert hidden == expect_hidden, (cams[c].name, k)
            checked += 1
    assert checked >= mine.sum()  # most samples lie inside the torso's outline in both views
    # seen from the right side, the same forearm is in front of the torso and fully visible
    assert visible[0, 1, mine].all()
    # the left forearm (raised) is visible from the left and at least partly hidden from the right
    left = tpl.part == PART_NAMES.index("l_forearm")
    assert visible[0, 0, left].all()
    assert not visible[0, 1, left].all()


def test_part_behind_the_camera_is_not_visible():
    # the camera at x = 0.5 looks along +x, away from the subject at the origin
    away = Camera.look_at("away", SIZE, 600.0, [0.5, 0.0, 1.0], [5.0, 0.0, 1.0])
    proj = project(SPREAD, [away, front_camera()])
    assert np.all(proj.depth[0, 0] < NEAR_M)
    _, visible = contour_points(proj, default_template())
    assert not visible[0, 0].any()
    assert visible[0, 1].mean() > 0.6
    labels = label_image(proj, 0, 0, (64, 48))
    assert np.all(labels == -1)


def test_batched_contours_equal_per_pose_calls():
    rng = np.random.default_rng(0)
    poses = np.repeat(SPREAD[None], 6, axis=0)
    poses[:, 6:] += rng.normal(scale=0.15, size=(6, N_DOF - 6))
    poses[:, :3] += rng.normal(scale=0.1, size=(6, 3))
    cams = [front_camera(), *side_cameras()]
    tpl = default_template(1.5)
    xy, visible = contour_points(project(poses, cams), tpl)
    assert xy.shape == (6, 3, tpl.n_points, 2) and visible.shape == (6, 3, tpl.n_points)
    assert visible.dtype == np.bool_
    for p in range(6):
        for c, cam in enumerate(cams):
            xy1, vis1 = contour_points(project(poses[p], [cam]), tpl)
            np.testing.assert_array_equal(xy1[0, 0], xy[p, c])
            np.testing.assert_array_equal(vis1[0, 0], visible[p, c])
    # not all the same: the poses differ and something is hidden somewhere
    assert not np.all(visible)
    assert np.ptp(xy[:, 0, 0, 0]) > 1.0


def test_contour_of_a_custom_template():
    """A one-sample template reproduces the side-line formula c(t) + rho(t) n."""
    cam = front_camera()
    proj = project(SPREAD, [cam])
    s = PART_NAMES.index("l_thigh")
    tpl = ContourTemplate(np.array([s, s]), np.array([0, 1]), np.array([0.25, 0.25]))
    xy, _ = contour_points(proj, tpl)
    c0, c1 = proj.centres[0, 0, s]
    rho = proj.radius_px[0, 0, s]
    u = (c1 - c0) / np.linalg.norm(c1 - c0)
    n = np.array([-u[1], u[0]])
    mid = c0 + 0.25 * (c1 - c0)
    r = rho[0] + 0.25 * (rho[1] - rho[0])
    np.testing.assert_allclose(xy[0, 0], [mid + r * n, mid - r * n], atol=1e-9)


def reference_labels(proj, p, c, size, offset=(0, 0)):
    """Per-pixel nearest front surface over all parts, in plain numpy.

    A round cross-section of radius ``r_m`` is nearest to the camera on its axis: at pixel
    distance ``d`` from the projected axis its front surface is at
    ``z(t) - r_m(t) sqrt(1 - (d / rho(t))^2)``.

    Returns
    -------
    labels : ndarray of shape (h, w) int
    clear : ndarray of shape (h, w) bool
        Pixels whose label does not hinge on a float tie (two parts at the same depth, as at a
        joint whose two cones share a radius, or a pixel on an outline).
    """
    w, h = size
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    xs += offset[0]
    ys += offset[1]
    fronts, margins = [], []
    for j in range(len(PART_NAMES)):
        a, b = proj.centres[p, c, j]
        z = proj.depth[p, c, j]
        rho, rm = proj.radius_px[p, c, j], proj.radius_m[j]
        ab = b - a
        t = np.clip(((xs - a[0]) * ab[0] + (ys - a[1]) * ab[1]) / (ab @ ab), 0.0, 1.0)
        d2 = (xs - a[0] - t * ab[0]) ** 2 + (ys - a[1] - t * ab[1]) ** 2
        r = (1 - t) * rho[0] + t * rho[1]
        inside = (d2 < r * r) & np.all(z > NEAR_M)
        bulge = np.sqrt(np.clip(1.0 - d2 / (r * r), 0.0, 1.0))
        front = (1 - t) * z[0] + t * z[1] - bulge * ((1 - t) * rm[0] + t * rm[1])
        fronts.append(np.where(inside, front, np.inf))
        margins.append(np.abs(d2 - r * r))
    fronts = np.stack(fronts)
    labels = np.where(np.isfinite(fronts.min(axis=0)), np.argmin(fronts, axis=0), -1)
    ordered = np.sort(np.minimum(fronts, 1e9), axis=0)  # 1e9: no part
    tie = (ordered[1] < 1e9) & (ordered[1] - ordered[0] < 1e-9)
    on_outline = np.min(np.stack(margins), axis=0) < 1e-6
    return labels, ~tie & ~on_outline


@pytest.mark.parametrize("which", ["front", "left_side"])
def test_label_image_matches_numpy(which):
    cams = {"front": front_camera(size=(96, 72), focal=90.0),
            "left_side": Camera.look_at("left_side", (96, 72), 90.0, [0.0, 4.0, 1.0], TARGET)}
    cam = cams[which]
    proj = project(np.stack([SPREAD, ARM_POSE]), [cam])
    for p in range(2):
        labels = label_image(proj, p, 0, cam.size)
        ref, clear = reference_labels(proj, p, 0, cam.size)
        assert labels.shape == (72, 96)
        assert clear.mean() > 0.99
        np.testing.assert_array_equal(labels[clear], ref[clear])
        assert len(np.unique(labels)) >= 6  # background and several parts are seen
        # a crop with an offset equals the same window of the full image
        crop = label_image(proj, p, 0, (30, 20), offset=(40, 25))
        np.testing.assert_array_equal(crop, labels[25:45, 40:70])
        ref_crop, _ = reference_labels(proj, p, 0, (30, 20), offset=(40, 25))
        np.testing.assert_array_equal(ref_crop, ref[25:45, 40:70])


def test_label_only_is_the_unoccluded_part():
    cam = side_cameras()[0]
    proj = project(ARM_POSE, [cam])
    full = label_image(proj, 0, 0, SIZE)
    s = PART_NAMES.index("r_forearm")
    alone = label_image(proj, 0, 0, SIZE, only=s)
    # the right forearm is fully behind the torso (or the left thigh) from the left side
    assert np.count_nonzero(alone == s) > 200
    assert np.count_nonzero(full == s) == 0
    t = PART_NAMES.index("torso")
    torso_alone = label_image(proj, 0, 0, SIZE, only=t)
    # parts seen in the full image are a subset of their unoccluded area
    assert np.all(torso_alone[full == t] == t)
