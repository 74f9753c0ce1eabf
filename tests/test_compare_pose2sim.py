"""benchmarks/compare_pose2sim.py: its Pose2Sim writers and readers, without Pose2Sim installed."""

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES
from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import read_calibration_toml
from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.keypoints import read_openpose_folder
from eetrack.io.trc import write_trc

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


if str(BENCHMARKS) not in sys.path:
    sys.path.insert(0, str(BENCHMARKS))
p2s = importlib.import_module("pose2sim_project")
compare = importlib.import_module("compare_pose2sim")

#: Pose2Sim 0.10.49's BLAZEPOSE skeleton as its TRC names the markers (RenderTree order, ids)
POSE2SIM_BLAZEPOSE = {
    "RHip": 24, "RKnee": 26, "RAnkle": 28, "RHeel": 30, "RBigToe": 32, "LHip": 23, "Lknee": 25,
    "LAnkle": 27, "LHeel": 29, "LBigToe": 31, "Nose": 0, "REye": 5, "LEye": 2, "RShoulder": 12,
    "RElbow": 14, "RWrist": 16, "RPinky": 18, "RIndex": 20, "RThumb": 22, "LShoulder": 11,
    "LElbow": 13, "LWrist": 15, "LPinky": 17, "LIndex": 19, "LThumb": 21,
}


def _cameras(n=2):
    return [Camera.look_at(f"C{c + 1}", (320, 240), 300.0, eye=(3 * np.cos(a), 3 * np.sin(a), 1.2),
                           target=(0, 0, 1), dist=[0.01, -0.002, 0.0, 0.0, 0.0])
            for c, a in enumerate(np.linspace(0, 2, n))]


def test_json_round_trip_through_eetracks_reader(tmp_path):
    rng = np.random.default_rng(0)
    T, C, K = 3, 2, len(LAYOUTS["blazepose_33"])
    xy = rng.uniform(0, 300, (T, C, 1, K, 2))
    confidence = rng.uniform(0.1, 1.0, (T, C, 1, K))
    confidence[1, 0, 0, 5:9] = 0.0  # absent keypoints
    xy[confidence == 0] = np.nan
    confidence[2, 1] = 0.0  # nobody in this view
    xy[2, 1] = np.nan
    folders = p2s.write_openpose_json(tmp_path / "pose", xy, confidence)
    assert [f.name for f in folders] == ["cam01_json", "cam02_json"]
    assert json.loads((tmp_path / "pose/cam02_json/cam02.000002.json").read_text())["people"] == []
    back = read_openpose_folder(tmp_path / "pose", ["cam01", "cam02"])
    assert back.layout == "blazepose_33" and back.n_frames == T
    np.testing.assert_allclose(back.confidence[:, :, :1], confidence)
    np.testing.assert_allclose(back.xy[:, :, :1], xy)


def test_calib_toml_keeps_the_cameras_in_order(tmp_path):
    cameras = _cameras(3)
    path = p2s.write_calib(tmp_path / "calibration" / "Calib.toml", cameras)
    back = read_calibration_toml(path)
    assert [c.name for c in back] == ["cam01", "cam02", "cam03"]
    points = np.array([[0.1, 0.2, 1.0], [-0.3, 0.1, 0.4]])
    for a, b in zip(cameras, back, strict=True):
        np.testing.assert_allclose(b.project(points), a.project(points), atol=1e-6)


def test_trc_of_pose2sim_names_maps_to_the_joints_at_their_frames(tmp_path):
    rng = np.random.default_rng(1)
    fps, T = 60.0, 8
    truth = rng.normal(0, 0.5, (T, len(JOINT_NAMES), 3))
    layout = LAYOUTS["blazepose_33"]
    J = {n: j for j, n in enumerate(JOINT_NAMES)}
    names = list(POSE2SIM_BLAZEPOSE)
    world = np.zeros((T, len(names), 3))
    for m, name in enumerate(names):
        keypoint = layout[POSE2SIM_BLAZEPOSE[name]]
        side, _, part = keypoint.partition("_")
        joint = f"{side[0]}_{part}"
        if joint in J:
            world[:, m] = truth[:, J[joint]]
    rows = np.arange(2, T - 1)  # trimmed at the start, the last frame dropped (filtering)
    trc = world[rows][..., [1, 2, 0]]  # (X, Y, Z)_trc = (y, z, x)_world
    trc[1, names.index("RElbow")] = 0.0  # never triangulated: Pose2Sim writes zeros
    path = tmp_path / "trial_2-6_filt_butterworth.trc"
    write_trc(path, names, rows / fps, trc, rate_hz=fps, start_frame=2)
    joints = p2s.trc_joints(path, POSE2SIM_BLAZEPOSE, fps, T)
    assert np.isnan(joints[[0, 1, T - 1]]).all()
    assert np.isnan(joints[rows[1], J["r_elbow"]]).all()
    joints[rows[1], J["r_elbow"]] = truth[rows[1], J["r_elbow"]]
    limbs = [J[n] for n in JOINT_NAMES if n[:2] in ("l_", "r_")]
    np.testing.assert_allclose(joints[rows][:, limbs], truth[rows][:, limbs], atol=1e-12)
    hips = truth[rows][:, [J["l_hip"], J["r_hip"]]].mean(axis=1)
    np.testing.assert_allclose(joints[rows, J["pelvis"]], hips, atol=1e-12)
    assert np.isnan(joints[:, J["head"]]).all()  # BlazePose has no head top
    with pytest.raises(RuntimeError, match="DataRate"):
        p2s.trc_joints(path, POSE2SIM_BLAZEPOSE, 30.0, T)


def test_scores_zero_for_the_truth_and_mirrored_labels_are_counted():
    rng = np.random.default_rng(2)
    truth = rng.normal(0, 0.3, (6, len(JOINT_NAMES), 3))
    frames = np.arange(1, 6)
    same = compare.score(truth, truth, frames)
    assert same["mpjpe_mm"] == 0 and same["mirrored"] == 0 and same["over_100mm"] == 0
    assert all(v == 0 for v in same["flexion_error_deg"].values())
    mirrored = compare.score(truth[:, compare.SWAP], truth, frames)
    assert mirrored["mirrored"] == 5
    shifted = compare.score(truth + np.array([0.05, 0.0, 0.0]), truth, frames)
    assert shifted["mpjpe_mm"] == pytest.approx(50.0) and shifted["offset_removed_mm"] < 1e-9


def test_straight_limbs_have_no_flexion():
    joints = np.zeros((1, len(JOINT_NAMES), 3))
    J = {n: j for j, n in enumerate(JOINT_NAMES)}
    for side, x in (("l_", 0.1), ("r_", -0.1)):
        for part, z in (("shoulder", 1.5), ("elbow", 1.2), ("wrist", 0.9), ("hip", 1.0),
                        ("knee", 0.5), ("ankle", 0.1)):
            joints[0, J[side + part]] = (x, 0.0, z)
    angles = compare.flexion_angles(joints)
    for value in angles.values():
        np.testing.assert_allclose(value, 0.0, atol=1e-6)
    joints[0, J["l_ankle"]] = (0.1, -0.4, 0.5)  # shank horizontal, backwards
    assert compare.flexion_angles(joints)["knee"][0, 0] == pytest.approx(90.0)
