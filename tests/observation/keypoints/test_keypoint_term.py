"""The keypoint term: it prefers the true pose, ignores what it should, and is robust."""

import numpy as np
import pytest

from eetrack.config.configfile import load_config
from eetrack.geometry.body import BodyShape, J, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.inference.tracker import TrackConfig
from eetrack.observation.keypoints.keypoint_term import KeypointConfig, KeypointObservation
from tests.poses import make_pose


def _cameras():
    return [Camera.look_at(f"c{i}", (640, 480), 600.0, eye, (0, 0, 1.0)) for i, eye in
            enumerate([(4, 0, 1.5), (0, 4, 1.5), (-3, -3, 1.5)])]


def _truth():
    shape = BodyShape()
    return shape, forward_kinematics(make_pose(l_shoulder_flexion=40, r_knee_flexion=30), shape)


def _observation(joints, cameras, rng, noise_px=1.0, config=None):
    xy = np.stack([cam.project(joints) for cam in cameras]) + rng.normal(0, noise_px, (3, 15, 2))
    return KeypointObservation(cameras, xy, np.full((3, 15), 0.9), config or KeypointConfig())


def test_the_true_pose_scores_best():
    rng = np.random.default_rng(0)
    cameras = _cameras()
    shape, joints = _truth()
    seen = _observation(joints, cameras, rng)
    poses = make_pose(l_shoulder_flexion=40, r_knee_flexion=30)[None] + np.concatenate(
        [np.zeros((1, 36)), rng.normal(0, 0.05, (50, 36))])
    loglik = seen(forward_kinematics(poses, shape))
    assert loglik.shape == (51,)
    assert np.argmax(loglik) == 0
    # moving the whole body by 10 cm costs more than moving it by 2 cm
    shifted = [seen((joints + np.array([d, 0, 0]))[None])[0] for d in (0.0, 0.02, 0.1)]
    assert shifted[0] > shifted[1] > shifted[2]


def test_missing_and_unconfident_detections_are_ignored():
    rng = np.random.default_rng(1)
    cameras = _cameras()
    _, joints = _truth()
    seen = _observation(joints, cameras, rng)
    xy = seen.xy.copy()
    xy[:, J["l_wrist"]] += 300.0  # a wild detection ...
    conf = seen.confidence.copy()
    conf[:, J["l_wrist"]] = 0.1  # ... below min_confidence
    xy[1, J["head"]] = np.nan  # and one missing
    quiet = KeypointObservation(cameras, xy, conf, seen.config)
    pose = joints[None]
    keep = np.ones((3, 15), bool)
    keep[:, J["l_wrist"]] = False
    keep[1, J["head"]] = False
    assert np.array_equal(quiet.weights > 0, keep)
    # with the wrist ignored, the score of the truth is as good as without the wild detection
    assert quiet(pose)[0] == pytest.approx(seen(pose)[0], abs=0.2)


def test_a_wrong_detection_costs_a_bounded_amount():
    rng = np.random.default_rng(2)
    cameras = _cameras()
    _, joints = _truth()
    seen = _observation(joints, cameras, rng)
    costs = []
    for offset in (100.0, 1000.0, 10000.0):
        xy = seen.xy.copy()
        xy[0, J["r_wrist"]] += offset
        costs.append(seen(joints[None])[0] - KeypointObservation(
            cameras, xy, seen.confidence, seen.config)(joints[None])[0])
    # Cauchy: log growth, one joint of 15 in one camera of 3
    assert costs[0] > 0 and costs[2] < 3 * costs[0]
    sigma = seen.config.sigma_height_fraction * 480
    assert costs[2] < seen.config.weight * np.log1p((1e4 / sigma) ** 2) / 14


def test_off_and_bad_configurations():
    cameras = _cameras()
    _, joints = _truth()
    off = _observation(joints, cameras, np.random.default_rng(3), config=KeypointConfig(weight=0))
    assert not off.active and off(joints[None])[0] == 0.0
    for bad in ({"sigma_height_fraction": 0.0}, {"weight": -1.0}, {"min_confidence": 2.0},
                {"weight": float("nan")}):
        (key,) = bad
        with pytest.raises(ValueError, match=key):
            KeypointConfig(**bad)
        with pytest.raises(ValueError, match=rf"(?=.*\[keypoints\])(?=.*{key})"):
            load_config(TrackConfig, None, {"keypoints": bad})


def test_compiled_term_equals_the_numpy_formula():
    # poses around the truth, one of them partly behind camera 0; missing, unconfident and
    # wild detections; every camera without a detection in one case
    rng = np.random.default_rng(4)
    cameras = _cameras()
    shape, joints = _truth()
    seen = _observation(joints, cameras, rng, noise_px=3.0)
    xy, conf = seen.xy.copy(), rng.uniform(0.0, 1.0, (3, 15))
    xy[0, :4] = np.nan
    xy[2, J["r_wrist"]] += 500.0
    poses = forward_kinematics(make_pose()[None] + rng.normal(0, 0.1, (40, 36)), shape)
    poses[0] += np.array([4.5, 0.0, 0.0])  # through camera 0 at (4, 0, 1.5)
    obs = KeypointObservation(cameras, xy, conf, seen.config)
    got, ref = obs(poses), obs.reference(poses)
    assert np.all(np.isfinite(got)) and np.all(got <= 0)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    behind = np.isnan(obs.residuals(poses[:1])[0, 0]) & np.isfinite(xy[0, :, 0])
    assert behind.sum() > 0  # detected joints of pose 0 behind camera 0
    none = KeypointObservation(cameras, xy, np.zeros((3, 15)), seen.config)
    np.testing.assert_array_equal(none(poses), 0.0)


def test_a_subset_is_the_term_of_those_joints_alone():
    """subset(idx) on joints[:, idx] equals the 15-joint term with the other joints unweighted."""
    rng = np.random.default_rng(5)
    cameras = _cameras()
    _, joints = _truth()
    seen = _observation(joints, cameras, rng, noise_px=3.0)
    idx = np.array([J["l_elbow"], J["l_wrist"]])
    poses = joints[None] + rng.normal(0, 0.05, (40, 15, 3))
    alone = KeypointObservation(cameras, seen.xy, np.where(np.isin(np.arange(15), idx),
                                                           seen.confidence, 0.0), seen.config)
    part = seen.subset(idx)
    assert part.xy.shape == (3, 2, 2) and part.confidence.shape == (3, 2)
    np.testing.assert_array_equal(part(poses[:, idx]), alone(poses))  # the same sums, in order
    np.testing.assert_allclose(part(poses[:, idx]), part.reference(poses[:, idx]), rtol=1e-12)
    assert not np.allclose(part(poses[:, idx]), seen(poses))


def test_many_poses_in_threads_give_the_bits_of_one_by_one(two_threads):
    from eetrack.geometry.cameras import PARALLEL_MIN_POINTS

    rng = np.random.default_rng(6)
    cameras = _cameras()
    shape, joints = _truth()
    seen = _observation(joints, cameras, rng, noise_px=3.0)
    n = PARALLEL_MIN_POINTS // 15 + 21  # chunked in threads
    poses = forward_kinematics(make_pose()[None] + rng.normal(0, 0.1, (n, 36)), shape)
    together = seen(poses)
    one_by_one = np.concatenate([seen(poses[i:i + 1]) for i in range(n)])  # the serial loop
    assert np.array_equal(together, one_by_one)
