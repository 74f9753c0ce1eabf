"""The limb table: tilt coordinates, limb states and joints, visibility (Fig. 4)."""

import numpy as np
import pytest

from eetrack.geometry.body import BodyShape, J, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.limbs import (
    LIMB_JOINTS,
    direction_from_tilt,
    limb_joints,
    limb_states_from_joints,
    limb_visibility,
    tilt_from_direction,
)
from tests.poses import random_poses


# --------------------------------------------------------------------------------- limb state
def test_tilt_coordinates_of_known_directions():
    down, up = [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]
    forward_30 = [np.sin(np.pi / 6), 0.0, -np.cos(np.pi / 6)]
    left_horizontal = [0.0, 1.0, 0.0]
    tilt = tilt_from_direction(np.array([down, up, forward_30, left_horizontal]))
    np.testing.assert_allclose(tilt, [[0, 0], [np.pi, 0], [np.pi / 6, 0], [0, np.pi / 2]],
                               atol=1e-12)
    # regular at straight down: a small tilt is the direction's horizontal component
    np.testing.assert_allclose(direction_from_tilt(np.array([1e-4, -2e-4])),
                               [1e-4, -2e-4, -1.0], atol=1e-7)
    t = np.random.default_rng(0).uniform(-2.2, 2.2, (500, 2))
    np.testing.assert_allclose(tilt_from_direction(direction_from_tilt(t)), t, atol=1e-9)


def test_limb_states_round_trip_to_joints():
    rng = np.random.default_rng(1)
    shape = BodyShape()
    joints = forward_kinematics(random_poses(rng, 200), shape).reshape(10, 20, 15, 3)
    states = limb_states_from_joints(joints)
    assert states.shape == (10, 20, 4, 5)
    assert np.all(np.hypot(states[..., 3], states[..., 4]) <= np.pi + 1e-12)
    proximal, distal = limb_joints(states, shape)
    np.testing.assert_allclose(proximal, joints[..., LIMB_JOINTS[:, 0], :], atol=1e-12)
    np.testing.assert_allclose(distal, joints[..., LIMB_JOINTS[:, 1], :], atol=1e-9)
    with pytest.raises(ValueError, match=r"\(\.\.\., 15, 3\)"):
        limb_states_from_joints(joints[..., :14, :])


# --------------------------------------------------------------------------------- visibility
def _arm_across_the_belly():
    """Standing subject facing +x, the left forearm horizontal across the front of the torso."""
    joints = np.zeros((15, 3))
    joints[J["pelvis"]], joints[J["thorax"]], joints[J["head"]] = [0, 0, 1.0], [0, 0, 1.5], [
        0, 0, 1.78]
    joints[J["l_shoulder"]], joints[J["r_shoulder"]] = [0, 0.19, 1.45], [0, -0.19, 1.45]
    joints[J["l_elbow"]], joints[J["l_wrist"]] = [0.2, 0.09, 1.2], [0.2, -0.09, 1.2]
    joints[J["r_elbow"]], joints[J["r_wrist"]] = [0, -0.26, 1.16], [0, -0.28, 0.9]
    for side, y in (("l", 0.1), ("r", -0.1)):
        joints[J[f"{side}_hip"]] = [0, y, 1.0]
        joints[J[f"{side}_knee"]] = [0, y, 0.55]
        joints[J[f"{side}_ankle"]] = [0, y, 0.1]
    return joints


def test_visibility_of_an_unoccluded_and_of_a_hidden_limb():
    joints = _arm_across_the_belly()
    shape = BodyShape.from_joints(joints)
    cameras = [Camera.look_at("front", (320, 240), 400.0, (4, 0, 1.2), (0, 0, 1.2)),
               Camera.look_at("back", (320, 240), 400.0, (-4, 0, 1.2), (0, 0, 1.2)),
               Camera.look_at("away", (320, 240), 400.0, (4, 0, 1.2), (8, 0, 1.2)),
               Camera.look_at("up", (320, 240), 400.0, (4, 0, 1.2), (0, 0, 1.6))]
    v = limb_visibility(joints, shape, cameras)
    assert v.shape == (4, 4)
    l_forearm, r_forearm, l_shin, r_shin = range(4)
    assert v[l_forearm, 0] == 1.0  # in front of everything
    assert v[l_forearm, 1] < 0.02  # behind the torso seen from the back
    assert v[r_forearm, 1] == 1.0 and v[l_shin, 1] == 1.0 and v[r_shin, 0] == 1.0
    assert np.all(v[:, 2] == 0.0)  # behind the camera
    # the bottom of an upward-looking camera's image cuts the shins (measured 0.34)
    np.testing.assert_allclose(v[[l_shin, r_shin], 3], 0.34, atol=0.05)
    assert np.all(v[[l_forearm, r_forearm], 3] == 1.0)
    assert np.all((v >= 0) & (v <= 1))
