"""Restarting part of a filter at the keypoints' pose (:mod:`eetrack.inference.recovery`)."""

import numpy as np
import pytest

from eetrack.geometry.body import DOF_INDEX, N_DOF, J
from eetrack.inference.filters import weighted_mean
from eetrack.inference.recovery import LIMBS, far_limbs, limbs_to_restart, reseed

YAW = DOF_INDEX["root_yaw"]


def _filter(yaw: float, n: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Particles (n, 36) around a pose heading ``yaw``, and log weights (n,)."""
    rng = np.random.default_rng(seed)
    particles = rng.normal(0.0, 0.05, (n, N_DOF))
    particles[:, YAW] += yaw
    return particles, rng.normal(0.0, 1.0, n)


def test_the_lightest_particles_restart_at_the_state():
    particles, logw = _filter(0.3)
    state = np.full(N_DOF, 0.2)
    out, new_logw = reseed(particles, logw, state, 0.25)
    lightest = np.argsort(logw)[:10]
    kept = np.setdiff1d(np.arange(40), lightest)
    np.testing.assert_allclose(out[lightest], np.repeat(state[None], 10, axis=0), atol=1e-12)
    np.testing.assert_array_equal(out[kept], particles[kept])
    np.testing.assert_allclose(np.exp(new_logw), 1 / 40)


@pytest.mark.parametrize("turns", [-2, 1, 3])
def test_the_restart_heads_where_the_filter_does_after_whole_turns(turns):
    """A filter that turned past pi, and a fitted yaw in (-pi, pi]: the same heading."""
    heading = 3.0 + 2 * np.pi * turns  # the filter's continuous yaw
    particles, logw = _filter(heading)
    state = np.zeros(N_DOF)
    state[YAW] = 3.1 - 2 * np.pi  # what the fit gives for a heading of 3.1 rad
    out, new_logw = reseed(particles, logw, state, 0.5)
    restarted = out[np.argsort(logw)[:20], YAW]
    np.testing.assert_allclose(restarted, 3.1 + 2 * np.pi * turns)
    # both groups average to the heading, not to the body turned round
    assert abs(weighted_mean(out, new_logw)[YAW] - heading) < 0.1
    assert state[YAW] == pytest.approx(3.1 - 2 * np.pi), "the caller's state was changed"


def _joints(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 0.3, (15, 3))


def test_a_limb_far_from_the_keypoints_is_found():
    triangulated = _joints()
    joints = triangulated.copy()
    joints[[J["r_elbow"], J["r_wrist"]]] += [0.0, 0.0, 0.15]  # the right arm 15 cm up
    joints[J["l_ankle"]] += [0.05, 0.0, 0.0]  # a foot 5 cm off: within the limit
    assert far_limbs(joints, triangulated, 100.0) == ("r_forearm",)
    assert far_limbs(joints, triangulated, 200.0) == ()
    triangulated[J["r_wrist"]] = np.nan  # a limb with a joint not triangulated is not judged
    assert far_limbs(joints, triangulated, 100.0) == ()


def test_a_limb_restart_changes_only_that_limbs_pose_entries():
    particles, logw = _filter(0.3)
    state = np.full(N_DOF, 0.7)
    out, new_logw = reseed(particles, logw, state, 0.25, ("r_forearm",))
    lightest = np.argsort(logw)[:10]
    arm = [i for name, i in DOF_INDEX.items() if name.startswith(("r_shoulder_", "r_elbow_"))]
    assert set(LIMBS["r_forearm"][1]) == set(arm)
    expected = particles.copy()
    expected[np.ix_(lightest, arm)] = 0.7
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_allclose(np.exp(new_logw), 1 / 40)


def test_a_limb_restarts_after_the_frames_it_has_been_far():
    misses, limbs = limbs_to_restart({}, ("r_forearm", "l_shin"), 2)
    assert misses == {"r_forearm": 1, "l_shin": 1} and limbs == ()  # a glitch of one frame
    misses, limbs = limbs_to_restart(misses, ("r_forearm",), 2)
    assert misses == {"r_forearm": 2} and limbs == ("r_forearm",)
    misses, limbs = limbs_to_restart(misses, ("l_shin",), 2)  # the leg's count started again
    assert misses == {"l_shin": 1} and limbs == ()
    assert limbs_to_restart({}, ("r_forearm",), 1)[1] == ("r_forearm",)
