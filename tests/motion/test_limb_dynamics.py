"""The limb dynamics of eq. (9): fitted to known random walks, propagated in the heading frame."""

import numpy as np
import pytest

from eetrack.geometry.body import BodyShape, forward_kinematics
from eetrack.geometry.limbs import (
    LIMB_JOINTS,
    LIMB_NAMES,
    direction_from_tilt,
    heading_yaw,
)
from eetrack.linalg import psd_sqrt
from eetrack.motion.limb_dynamics import (
    fit_limb_dynamics,
    limb_covariances,
    propagate_limb,
)


# ----------------------------------------------------------------------------------- dynamics
def _random_walk_clips(rng, yaw, std_p, std_dir, n_clips=40, T=100):
    """Clips whose four limbs random-walk with heading-frame std ``std_p`` and ``std_dir``."""
    shape = BodyShape()
    base = forward_kinematics(np.concatenate([[0, 0, 1, 0, 0, yaw], np.zeros(30)]), shape)
    lengths = np.array([shape.lengths[name] for name in LIMB_NAMES])
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.array([[c, -s], [s, c]])
    clips = []
    for _ in range(n_clips):
        dp = rng.normal(0, std_p, (T, 4, 3))
        dp[..., :2] = dp[..., :2] @ turn.T
        dd = rng.normal(0, std_dir, (T, 4, 2)) @ turn.T
        p = base[LIMB_JOINTS[:, 0]] + np.cumsum(dp, axis=0)
        tilt = np.array([0.2, -0.1]) + np.cumsum(dd, axis=0)
        joints = np.repeat(base[None], T, axis=0)
        joints[:, LIMB_JOINTS[:, 0]] = p
        joints[:, LIMB_JOINTS[:, 1]] = p + lengths[:, None] * direction_from_tilt(tilt)
        clips.append(joints)
    return clips


def test_fit_limb_dynamics_recovers_a_known_random_walk_in_the_heading_frame():
    rng = np.random.default_rng(2)
    std_p, std_dir = np.array([0.02, 0.006, 0.003]), np.array([0.04, 0.01])
    clips = _random_walk_clips(rng, yaw=2.0, std_p=std_p, std_dir=std_dir)
    assert np.allclose(heading_yaw(clips[0]), 2.0)
    dynamics = fit_limb_dynamics(clips, fps=60.0)
    assert dynamics["fps"] == 60.0
    for i in range(4):  # axes forward, left, up whatever the walking direction
        np.testing.assert_allclose(np.sqrt(np.diag(dynamics["sigma_p"][i])), std_p, rtol=0.05)
        np.testing.assert_allclose(np.sqrt(np.diag(dynamics["sigma_dir"][i])), std_dir,
                                   rtol=0.05)
    # at twice the frame rate the steps are half as long
    sigma_p, sigma_dir = limb_covariances(dynamics, 120.0)
    np.testing.assert_allclose(sigma_p, dynamics["sigma_p"] / 4, rtol=1e-9)
    np.testing.assert_allclose(sigma_dir, dynamics["sigma_dir"] / 4, rtol=1e-9)


def test_propagation_noise_is_turned_into_the_heading():
    rng = np.random.default_rng(3)
    sqrt_p = psd_sqrt(np.diag([0.02, 0.0, 0.0]) ** 2)  # forward only
    sqrt_dir = psd_sqrt(np.diag([0.05, 0.0]) ** 2)
    states = np.zeros((20000, 5))
    moved = propagate_limb(states, sqrt_p, sqrt_dir, np.pi / 2, 1.0, rng)  # facing world +y
    np.testing.assert_allclose(moved[:, [0, 2, 3]], 0.0, atol=1e-12)
    assert moved[:, 1].std() == pytest.approx(0.02, rel=0.03)
    assert moved[:, 4].std() == pytest.approx(0.05, rel=0.03)
    assert propagate_limb(states, sqrt_p, sqrt_dir, 0.0, 0.5, rng)[:, 0].std() == pytest.approx(
        0.01, rel=0.03)
    # states stay canonical (|tilt| <= pi) and the direction is continuous across straight up
    near_up = np.tile([0.0, 0.0, 0.0, np.pi - 0.01, 0.0], (2000, 1))
    out = propagate_limb(near_up, np.zeros((3, 3)), psd_sqrt(np.eye(2) * 0.1**2), 0.0, 1.0, rng)
    assert np.all(np.hypot(out[:, 3], out[:, 4]) <= np.pi + 1e-12)
    assert np.all(direction_from_tilt(out[:, 3:])[:, 2] > np.cos(0.6))
