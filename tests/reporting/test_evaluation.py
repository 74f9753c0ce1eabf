"""HumanEva-style errors: hand-computed values, validity, pelvis-relative error, leg swaps."""

import json

import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES
from eetrack.reporting.evaluation import joint_errors_mm, left_right_swaps, summarise

L_KNEE, L_ANKLE, R_KNEE, R_ANKLE = (JOINT_NAMES.index(n)
                                    for n in ("l_knee", "l_ankle", "r_knee", "r_ankle"))


def poses(T=2, seed=0):
    return np.random.default_rng(seed).normal(scale=0.3, size=(T, 15, 3))


def test_constant_offset_gives_hand_computed_errors():
    truth = poses()
    estimate = truth + np.array([0.003, 0.004, 0.0])  # a 3-4-5 triangle: 5 mm everywhere
    estimate[1, 0] += [0.0, 0.0, 0.012]  # frame 1 pelvis: sqrt(3^2 + 4^2 + 12^2) = 13 mm
    errors = joint_errors_mm(estimate, truth)
    expected = np.full((2, 15), 5.0)
    expected[1, 0] = 13.0
    np.testing.assert_allclose(errors, expected, atol=1e-9)
    s = summarise(estimate, truth)
    np.testing.assert_allclose(s.per_frame_error_mm, [5.0, 5.0 + 8.0 / 15], atol=1e-9)
    assert s.mean_error_mm == pytest.approx(5.0 + 4.0 / 15)
    assert s.max_frame_error_mm == pytest.approx(5.0 + 8.0 / 15)
    assert list(s.per_joint_error_mm) == list(JOINT_NAMES)
    assert s.per_joint_error_mm["pelvis"] == pytest.approx(9.0)
    assert s.per_joint_error_mm["head"] == pytest.approx(5.0)
    assert s.n_valid == 2
    # pelvis-relative: frame 0 is a pure translation (0 mm); in frame 1 the pelvis moved 12 mm
    # more than the others, so each of the 14 other joints is 12 mm off relative to it
    np.testing.assert_allclose(s.relative_per_frame_error_mm, [0.0, 12.0], atol=1e-9)
    assert s.relative_mean_error_mm == pytest.approx(6.0)
    assert s.relative_per_joint_error_mm["pelvis"] == 0.0


def test_invalid_frames_are_excluded():
    truth = poses(T=3)
    estimate = truth.copy()
    estimate[1] += [1.0, 0.0, 0.0]  # 1000 mm off, but invalid
    estimate[2] += [0.0, 0.0, 0.002]
    valid = np.array([True, False, True])
    errors = joint_errors_mm(estimate, truth, valid)
    assert np.isnan(errors[1]).all() and not np.isnan(errors[[0, 2]]).any()
    s = summarise(estimate, truth, valid)
    assert s.n_valid == 2 and s.mean_error_mm == pytest.approx(1.0)
    truth[2, 3] = np.nan  # truth with NaN makes the frame invalid too
    s = summarise(estimate, truth, valid)
    assert s.n_valid == 1 and s.mean_error_mm == pytest.approx(0.0)
    d = json.loads(json.dumps(s.to_dict(), allow_nan=False))
    assert d["per_frame_error_mm"][1:] == [None, None] and d["n_valid"] == 1


def test_pelvis_relative_error_of_translated_pose_is_zero():
    truth = poses(T=4, seed=1)
    estimate = truth + np.random.default_rng(2).normal(size=(4, 1, 3))  # a shift per frame
    np.testing.assert_allclose(joint_errors_mm(estimate, truth, relative_to_pelvis=True), 0.0,
                               atol=1e-9)
    s = summarise(estimate, truth)
    assert s.relative_mean_error_mm == pytest.approx(0.0, abs=1e-9)
    assert s.mean_error_mm > 100


def test_no_valid_frame_gives_nan_and_json_none():
    truth = poses()
    s = summarise(truth, truth, np.zeros(2, bool))
    assert s.n_valid == 0 and np.isnan(s.mean_error_mm)
    d = s.to_dict()
    assert d["mean_error_mm"] is None and d["per_joint_error_mm"]["head"] is None
    json.dumps(d, allow_nan=False)


def test_bad_inputs():
    truth = poses()
    with pytest.raises(ValueError, match=r"estimate must have the shape of truth \(2, 15, 3\)"):
        summarise(truth[:, :14], truth)
    with pytest.raises(ValueError, match=r"truth must have shape \(T, 15, 3\)"):
        joint_errors_mm(truth[0], truth[0])
    with pytest.raises(ValueError, match=r"valid must be a bool array of shape \(2,\)"):
        joint_errors_mm(truth, truth, np.ones(3, bool))
    estimate = truth.copy()
    estimate[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"estimate is not finite in valid frames \[1\]"):
        summarise(estimate, truth)
    assert summarise(estimate, truth, np.array([True, False])).n_valid == 1


def test_left_right_swap_detection():
    truth = poses(T=4, seed=3)
    truth[:, [L_KNEE, L_ANKLE], 1] += 0.1  # legs 20 cm apart in y at least on average
    truth[:, [R_KNEE, R_ANKLE], 1] -= 0.1
    estimate = truth + 0.005
    estimate[1, [L_KNEE, L_ANKLE, R_KNEE, R_ANKLE]] = truth[1, [R_KNEE, R_ANKLE, L_KNEE, L_ANKLE]]
    estimate[3, [L_KNEE, L_ANKLE, R_KNEE, R_ANKLE]] = truth[3, [R_KNEE, R_ANKLE, L_KNEE, L_ANKLE]]
    valid = np.array([True, True, True, False])
    np.testing.assert_array_equal(left_right_swaps(estimate, truth, valid),
                                  [False, True, False, False])
    # legs closer together than the margin are not called swapped
    close = truth.copy()
    close[:, [R_KNEE, R_ANKLE]] = close[:, [L_KNEE, L_ANKLE]] + 0.01
    swapped = close.copy()
    swapped[:, [L_KNEE, L_ANKLE, R_KNEE, R_ANKLE]] = close[:, [R_KNEE, R_ANKLE, L_KNEE, L_ANKLE]]
    assert not left_right_swaps(swapped, close).any()
    assert left_right_swaps(swapped, close, margin_mm=5.0).all()
