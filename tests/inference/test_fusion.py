"""The output pose of ``ee``: the pose filter's joints fused with the limb estimates."""

import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES, BodyShape, forward_kinematics
from eetrack.geometry.kinematics import impose_lengths
from eetrack.geometry.limbs import LIMB_JOINTS, limb_joints, limb_states_from_joints
from eetrack.inference.endeffectors import LimbEstimate
from eetrack.inference.fusion import fuse_end_effectors, joint_spread
from tests.poses import make_pose

J = {name: i for i, name in enumerate(JOINT_NAMES)}
SHAPE = BodyShape()
TRUTH = forward_kinematics(make_pose(l_shoulder_flexion=30, l_elbow_flexion=40,
                                     r_hip_flexion=20, r_knee_flexion=30)[None], SHAPE)[0]


def _estimate(joints, cov=0.0, direction_std=0.0):
    states = limb_states_from_joints(joints)
    proximal, distal = limb_joints(states, SHAPE)
    return LimbEstimate(states, proximal, distal, np.tile(cov * np.eye(3), (4, 1, 1)),
                        np.full(4, direction_std), np.ones((4, 3)), np.full(4, 100.0), 0)


def _pose_with_limbs_off(offset):
    """The true pose with its eight limb joints moved (a pose model's representation error)."""
    pose = TRUTH.copy()
    pose[LIMB_JOINTS.ravel()] += offset
    return impose_lengths(pose, SHAPE)


def test_a_confident_limb_estimate_corrects_the_pose_and_keeps_the_lengths():
    pose = _pose_with_limbs_off(np.array([0.05, -0.03, 0.02]))
    fused, used = fuse_end_effectors(pose, np.zeros(15), _estimate(TRUTH), SHAPE, 0.002, 0.005,
                                     np.ones(4), 0.08, 3.0)
    assert used.all()
    before = np.linalg.norm(pose - TRUTH, axis=1)[LIMB_JOINTS.ravel()].mean()
    after = np.linalg.norm(fused - TRUTH, axis=1)[LIMB_JOINTS.ravel()].mean()
    assert before > 0.04 and after < 0.005
    # the joints off the limbs stay the pose filter's
    others = np.setdiff1d(np.arange(15), LIMB_JOINTS.ravel())
    np.testing.assert_allclose(fused[others], pose[others], atol=1e-12)
    np.testing.assert_allclose(impose_lengths(fused, SHAPE), fused, atol=1e-12)


def test_equal_variances_give_the_midpoint():
    # the proximal joints: pose variance sigma_pose^2 + spread, limb variance sigma_p^2
    pose = _pose_with_limbs_off(np.zeros(3))
    shifted = TRUTH.copy()
    # the limb estimate 2 cm to the side, across the bones (the pose bends in the x-z plane)
    shifted[LIMB_JOINTS.ravel()] += np.array([0.0, 0.02, 0.0])
    spread = np.zeros(15)
    spread[LIMB_JOINTS.ravel()] = 0.03**2 - 0.02**2  # pose variance 0.02^2 + spread = 0.03^2
    fused, used = fuse_end_effectors(pose, spread, _estimate(shifted), SHAPE, 0.03, 1e-6,
                                     np.ones(4), 0.02, 3.0)
    assert used.all()
    # before the lengths are imposed the proximal joints are the midpoints; imposing the upper
    # arm's and thigh's lengths moves them by well under a millimetre here
    np.testing.assert_allclose(fused[LIMB_JOINTS[:, 0], 1], TRUTH[LIMB_JOINTS[:, 0], 1] + 0.01,
                               atol=1e-3)


def test_a_lost_or_unseen_limb_is_left_out():
    pose = _pose_with_limbs_off(np.zeros(3))
    lost = TRUTH.copy()
    lost[[J["l_elbow"], J["l_wrist"]]] += np.array([0.0, 0.6, 0.0])  # the l_forearm filter, lost
    weights = np.array([1.0, 1.0, 1.0, 0.0])  # the right shin is not seen
    shifted = lost.copy()
    shifted[[J["r_knee"], J["r_ankle"]]] += np.array([0.05, 0.0, 0.0])
    fused, used = fuse_end_effectors(pose, np.zeros(15), _estimate(shifted), SHAPE, 0.03, 0.1,
                                     weights, 0.08, 3.0)
    assert used.tolist() == [False, True, True, False]
    for joint in ("l_elbow", "l_wrist", "r_knee", "r_ankle"):
        np.testing.assert_allclose(fused[J[joint]], pose[J[joint]], atol=1e-9)


def test_joint_spread_is_the_weighted_variance():
    rng = np.random.default_rng(3)
    joints = rng.normal(0, 1, (2000, 15, 3)) * np.linspace(0.01, 0.1, 15)[None, :, None]
    spread = joint_spread(joints, np.zeros(2000))
    np.testing.assert_allclose(spread, np.linspace(0.01, 0.1, 15) ** 2, rtol=0.1)
    # a single heavy particle: no spread
    logw = np.full(2000, -1e6)
    logw[7] = 0.0
    assert joint_spread(joints, logw) == pytest.approx(np.zeros(15), abs=1e-12)
