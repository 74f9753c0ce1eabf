"""Tests of the random-walk dynamics: step sizes, frame-rate scaling, joint limits, seeding."""

import dataclasses

import numpy as np
import pytest

from eetrack.geometry.body import DOF_NAMES, N_DOF, BodyShape, pose_limits
from eetrack.motion.random_walk import REFERENCE_FPS, RandomWalk, RandomWalkConfig


def centre_of_limits():
    """A pose in the middle of every joint range (far from the limits), root at the origin."""
    lo, hi = pose_limits()
    bounded = np.isfinite(lo) & np.isfinite(hi)
    return np.where(bounded, 0.5 * (np.where(bounded, lo, 0.0) + np.where(bounded, hi, 0.0)), 0.0)


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_empirical_std_matches_config(fps):
    config = RandomWalkConfig()
    walk = RandomWalk(config, BodyShape(), fps)
    expected = config.std() * REFERENCE_FPS / fps
    np.testing.assert_allclose(walk.std, expected, rtol=1e-12)
    P = 20000
    start = np.repeat(centre_of_limits()[None], P, axis=0)
    rng = np.random.default_rng(0)
    out = walk.propagate(start, 1.0, rng)
    assert out.shape == (P, N_DOF)
    step = out - start
    # standard error of a std estimate is std / sqrt(2 P) = 0.5 %: 3 % is six of them
    np.testing.assert_allclose(step.std(axis=0), expected, rtol=0.03)
    np.testing.assert_allclose(step.mean(axis=0), 0.0, atol=5 * expected.max() / np.sqrt(P))
    # independent entries: the correlation of two entries is ~0
    corr = np.corrcoef(step[:, [0, 20]].T)[0, 1]
    assert abs(corr) < 0.03
    # the annealing scale multiplies the step
    half = walk.propagate(start, 0.5, np.random.default_rng(1)) - start
    np.testing.assert_allclose(half.std(axis=0), 0.5 * expected, rtol=0.03)


def test_std_per_dof_follows_the_config():
    values = {f.name: 0.001 * (i + 1) for i, f in enumerate(dataclasses.fields(RandomWalkConfig))}
    config = RandomWalkConfig(**values)
    std = dict(zip(DOF_NAMES, config.std(), strict=True))
    expected = {
        "root_x": "root_position_m", "root_y": "root_position_m", "root_z": "root_height_m",
        "root_roll": "root_tilt_rad", "root_pitch": "root_tilt_rad", "root_yaw": "root_yaw_rad",
        "waist_flexion": "trunk_rad", "waist_twist": "trunk_rad", "neck_bend": "trunk_rad",
        "l_clavicle_elevation": "clavicle_rad", "r_clavicle_protraction": "clavicle_rad",
        "l_shoulder_flexion": "shoulder_rad", "r_shoulder_flexion": "shoulder_rad",
        "l_shoulder_abduction": "shoulder_minor_rad", "r_shoulder_rotation": "shoulder_minor_rad",
        "l_elbow_flexion": "elbow_rad", "r_elbow_carrying": "hinge_minor_rad",
        "l_hip_flexion": "hip_rad", "r_hip_abduction": "hip_minor_rad",
        "l_hip_rotation": "hip_minor_rad", "r_knee_flexion": "knee_rad",
        "l_knee_valgus": "hinge_minor_rad",
    }
    for dof, field in expected.items():
        assert std[dof] == values[field], dof
    assert len(std) == N_DOF and all(v > 0 for v in std.values())


def test_samples_respect_joint_limits():
    lo, hi = pose_limits()
    walk = RandomWalk(RandomWalkConfig(), BodyShape(), 25.0)
    rng = np.random.default_rng(2)
    P = 5000
    for start in (np.where(np.isfinite(hi), hi, 0.0), np.where(np.isfinite(lo), lo, 0.0)):
        x = np.repeat(start[None], P, axis=0)
        for _ in range(3):
            x = walk.propagate(x, 10.0, rng)
            assert np.all((x >= lo) & (x <= hi))
        bounded = np.isfinite(lo)
        # clipping, not rejection: many samples sit exactly on the limit they started at
        at_limit = np.mean(x[:, bounded] == start[bounded], axis=0)
        assert np.all(at_limit > 0.2)
    # root position and heading are unbounded: no clipping there
    far = np.zeros((P, N_DOF))
    far[:, 5] = 100.0
    y = walk.propagate(far, 1.0, rng)
    assert np.isclose(y[:, 5].mean(), 100.0, atol=0.01) and y[:, 5].std() > 0


def test_same_seed_same_samples():
    walk = RandomWalk(RandomWalkConfig(), BodyShape(), 60.0)
    x = np.repeat(centre_of_limits()[None], 10, axis=0)
    a = walk.propagate(x, 1.0, np.random.default_rng(5))
    b = walk.propagate(x, 1.0, np.random.default_rng(5))
    c = walk.propagate(x, 1.0, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    np.testing.assert_array_equal(x, np.repeat(centre_of_limits()[None], 10, axis=0))  # no mutation
