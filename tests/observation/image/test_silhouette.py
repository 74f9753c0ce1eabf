"""Tests of the silhouette term: kernel vs a label-image reference, and its response to poses."""

import numpy as np

from eetrack.geometry.body import BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.projection import label_image, project_parts
from eetrack.observation.image.chamfer import select_edge_points
from eetrack.observation.image.silhouette import (
    interior_points,
    interior_template,
    silhouette_error_reference,
    silhouette_errors,
)
from tests.poses import make_pose

SHAPE = BodyShape()
SIZE = (320, 240)
CAMERAS = [Camera.look_at("front", SIZE, 380.0, (4.0, 0.3, 1.5), (0, 0, 0.9)),
           Camera.look_at("side", SIZE, 380.0, (0.5, 4.0, 1.4), (0, 0, 0.9))]


TRUE = make_pose(l_shoulder_abduction=40, r_elbow_flexion=60, l_hip_flexion=25, l_knee_flexion=30)


def observed():
    """Foreground masks of the true pose and foreground points near it."""
    proj = project_parts(forward_kinematics(TRUE[None], SHAPE), SHAPE.radii_array(), CAMERAS)
    fg = np.stack([label_image(proj, 0, c, SIZE) >= 0 for c in range(len(CAMERAS))])
    points = [select_edge_points(fg[c], interior_points(proj, interior_template())[0, c], 20.0,
                                 150) for c in range(len(CAMERAS))]
    return fg, points


def test_kernel_agrees_with_label_image_reference():
    fg, points = observed()
    rng = np.random.default_rng(3)
    poses = np.repeat(TRUE[None], 12, axis=0)
    poses[:, :3] += rng.normal(0, 0.05, (12, 3))
    poses[:, 6:] += rng.normal(0, 0.2, (12, 30))
    proj = project_parts(forward_kinematics(poses, SHAPE), SHAPE.radii_array(), CAMERAS)
    template = interior_template()
    fast = silhouette_errors(proj, template, fg, points)
    inner = interior_points(proj, template)
    for p in range(len(poses)):
        for c in range(len(CAMERAS)):
            labels = label_image(proj, p, c, SIZE)
            ref = silhouette_error_reference(labels, inner[p, c], fg[c], points[c])
            assert abs(fast[p, c] - ref) < 1e-9


def test_zero_at_the_true_pose_and_growing_with_displacement():
    fg, points = observed()
    shifts = np.array([0.0, 0.03, 0.08, 0.2])
    poses = np.repeat(TRUE[None], len(shifts), axis=0)
    poses[:, 1] += shifts
    proj = project_parts(forward_kinematics(poses, SHAPE), SHAPE.radii_array(), CAMERAS)
    s = silhouette_errors(proj, interior_template(), fg, points)
    assert np.all(s[0] == 0.0)
    # a sideways shift is seen by the front camera: the error grows with it
    assert np.all(np.diff(s[:, 0]) > 0)
    assert s[-1, 0] > 0.3


def test_interior_points_lie_inside_their_part():
    proj = project_parts(forward_kinematics(TRUE[None], SHAPE), SHAPE.radii_array(), CAMERAS)
    template = interior_template()
    inner = interior_points(proj, template)
    for c in range(len(CAMERAS)):
        for k, s in enumerate(template.part):
            x, y = np.round(inner[0, c, k]).astype(int)
            only = label_image(proj, 0, c, SIZE, only=int(s))
            assert only[y, x] == s


def test_empty_foreground_counts_the_whole_model_as_missing():
    proj = project_parts(forward_kinematics(TRUE[None], SHAPE), SHAPE.radii_array(), CAMERAS)
    fg = np.zeros((2, SIZE[1], SIZE[0]), dtype=bool)
    s = silhouette_errors(proj, interior_template(), fg, [np.empty((0, 2))] * 2)
    np.testing.assert_allclose(s, 0.5)
