"""Tests of the error figures: per-joint error bars and the error over time."""

import cv2
import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES, N_DOF, BodyShape, forward_kinematics
from eetrack.reporting.overlays import SKELETON_BONES
from eetrack.reporting.plots import error_over_time, per_joint_error_bars, skeleton_3d_image


def test_per_joint_error_bars_single_and_grouped(tmp_path):
    rng = np.random.default_rng(0)
    single = {j: float(v) for j, v in zip(JOINT_NAMES, rng.uniform(20, 90, 15), strict=True)}
    path = per_joint_error_bars(single, tmp_path / "one.png", figsize=(8, 4), dpi=50)
    image = cv2.imread(str(path))
    assert image is not None and image.shape == (200, 400, 3)
    assert image.std() > 10, "the figure is blank"
    grouped = {"a": single, "b": {j: v * 1.5 for j, v in single.items() if j != "head"}}
    path = per_joint_error_bars(grouped, tmp_path / "sub" / "two.png", title="x")
    image = cv2.imread(str(path))
    assert image is not None and image.shape == (450, 1000, 3)


@pytest.mark.parametrize(("errors", "match"), [
    ({"pelvis": 10.0, "neck": 20.0}, "unknown joint names.*neck"),
    ({"a": {"pelvis": 1.0}, "b": {"hand": 1.0}}, "unknown joint names.*hand.*method 'b'"),
    ({"a": {"pelvis": 1.0}, "pelvis": 2.0}, "not a mix"),
    ({"pelvis": -1.0}, "negative"),
    ({}, "no errors"),
])
def test_per_joint_error_bars_rejects_bad_input(tmp_path, errors, match):
    with pytest.raises(ValueError, match=match):
        per_joint_error_bars(errors, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_error_over_time_with_gaps_and_threshold(tmp_path):
    frames = np.arange(100, 160)
    ours = np.linspace(40, 90, 60)
    ours[10:20] = np.nan
    ours[22] = np.nan  # frame 21 becomes an isolated point
    lost = np.full(60, np.nan)
    path = error_over_time(frames, {"ours": ours, "lost": lost, "other": ours + 100},
                           tmp_path / "time.png", threshold_mm=150, figsize=(6, 3), dpi=80)
    image = cv2.imread(str(path))
    assert image is not None and image.shape == (240, 480, 3)
    assert image.std() > 10


def test_error_over_time_rejects_mismatched_lengths(tmp_path):
    with pytest.raises(ValueError, match=r"'b'.*shape \(9,\).*10 frames"):
        error_over_time(np.arange(10), {"a": np.zeros(10), "b": np.zeros(9)}, tmp_path / "t.png")
    with pytest.raises(ValueError, match=r"frames must have shape \(T,\)"):
        error_over_time(np.zeros((2, 5)), {"a": np.zeros(10)}, tmp_path / "t.png")
    with pytest.raises(ValueError, match="no errors"):
        error_over_time(np.arange(10), {}, tmp_path / "t.png")


def test_skeleton_3d_image_draws_each_skeleton_in_its_colours():
    pose = np.zeros(N_DOF)
    pose[2] = 0.95
    joints = forward_kinematics(pose, BodyShape())
    red, blue = [(1.0, 0.0, 0.0)] * len(SKELETON_BONES), [(0.0, 0.0, 1.0)] * len(SKELETON_BONES)
    image = skeleton_3d_image([(joints, SKELETON_BONES, red),
                               (joints + np.array([0.6, 0, 0]), SKELETON_BONES, blue)], (320, 240),
                              cameras=np.array([[0.5, 0.5, 1.0]]), title="frame 3")
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    pixels = image.reshape(-1, 3).astype(int)
    for bgr in ((0, 0, 255), (255, 0, 0)):  # the red and the blue skeleton, BGR
        assert (np.abs(pixels - bgr).max(axis=1) < 60).sum() > 30, bgr
    lost = joints.copy()
    lost[3] = np.nan  # a skeleton with a missing joint is left out
    alone = skeleton_3d_image([(lost, SKELETON_BONES, red)], (320, 240)).reshape(-1, 3)
    assert (np.abs(alone.astype(int) - (0, 0, 255)).max(axis=1) < 60).sum() == 0
    with pytest.raises(ValueError, match="at least 16x16"):
        skeleton_3d_image([], (8, 8))
