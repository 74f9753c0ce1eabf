"""Exports of an output folder (TRC, C3D, BVH, CSV, overlay video), each read back independently."""

import csv
import json
import shutil
import struct

import cv2
import numpy as np
import pytest

from eetrack.cli import main
from eetrack.export.exports import ExportError, export, load_output
from eetrack.export.video import CODECS, export_video
from eetrack.geometry.body import DOF_INDEX, JOINT_NAMES, N_DOF, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.limbs import LIMB_NAMES
from eetrack.io.sequence import GroundTruth, write_sequence
from eetrack.io.trc import read_trc
from tests.poses import make_pose

SHAPE = BodyShape(lengths={**BodyShape().lengths, "l_thigh": 0.45, "r_upperarm": 0.31})
FIRST, T, FPS = 10, 12, 25.0
MISSING_ROW = 4  # a frame that was not tracked at all
PARTIAL_ROW, PARTIAL_JOINT = 7, JOINT_NAMES.index("r_wrist")  # one joint missing
MARKERS = [*JOINT_NAMES] + [f"{limb}_{end}" for limb in LIMB_NAMES for end in ("proximal",
                                                                              "distal")]
HALF_MM = 0.5e-3


def walking_poses(n: int) -> np.ndarray:
    """A pose sequence that moves and turns (the root's heading goes past +-180 degrees)."""
    s = np.linspace(0.0, 1.0, n)
    poses = np.array([make_pose(l_shoulder_flexion=60 * np.sin(6 * x), r_shoulder_abduction=40 * x,
                                l_elbow_flexion=90 * x, l_hip_flexion=30 * np.sin(6 * x),
                                r_knee_flexion=70 * x, waist_bend=15 * x, waist_twist=-20 * x,
                                neck_flexion=20 * x, l_clavicle_elevation=10 * x) for x in s])
    poses[:, 0], poses[:, 1] = 0.8 * s, -0.3 * s
    poses[:, DOF_INDEX["root_yaw"]] = np.deg2rad(150 + 70 * s)
    return poses


@pytest.fixture(scope="module")
def truth():
    joints = forward_kinematics(walking_poses(T), SHAPE)
    joints[MISSING_ROW] = np.nan
    joints[PARTIAL_ROW, PARTIAL_JOINT] = np.nan
    ends = np.stack([joints[:, [3, 4]], joints[:, [6, 7]], joints[:, [9, 10]],
                     joints[:, [12, 13]]], axis=1) + 0.01  # the limb filters' own estimates
    return joints, ends


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """A tiny sequence folder at 25 fps (two cameras, grey images) with ground truth."""
    cams = [Camera.look_at(f"cam{i}", (96, 72), 80, eye=eye, target=(0, 0, 0.9))
            for i, eye in enumerate([(5, 0, 1.5), (0, 5, 1.5)])]
    n = FIRST + T + 2
    images = ([np.full((72, 96, 3), 40 + 5 * t, np.uint8)] * 2 for t in range(n))
    gt = forward_kinematics(np.tile(make_pose(), (n, 1)), SHAPE)
    return write_sequence(tmp_path_factory.mktemp("seq") / "tiny", cams, images,
                          GroundTruth(gt), fps=FPS)


def write_output(folder, joints, ends, sequence, status="complete"):
    folder.mkdir()
    frames = np.arange(FIRST, FIRST + joints.shape[0])
    np.savez(folder / "joints.npz", joints=joints, frames=frames, joint_names=np.array(JOINT_NAMES),
             poses=np.zeros((joints.shape[0], N_DOF)), end_effectors=ends)
    report = {"sequence": str(sequence), "frames": frames.tolist(), "status": status,
              "body_lengths_m": SHAPE.lengths,
              "body_radii_m": {k: list(v) for k, v in SHAPE.radii.items()}}
    (folder / "report.json").write_text(json.dumps(report))
    return folder


@pytest.fixture(scope="module")
def output(truth, sequence, tmp_path_factory):
    return write_output(tmp_path_factory.mktemp("out") / "run", *truth, sequence)


def expected_markers(truth):
    joints, ends = truth
    return np.concatenate([joints, ends.reshape(T, -1, 3)], axis=1)  # (T, 23, 3)


def test_load_output_reads_the_rate_from_the_sequence(output, sequence, tmp_path, truth):
    tracked = load_output(output)
    assert tracked.fps == FPS and "sequence.toml" in tracked.fps_source
    assert tracked.marker_names == MARKERS
    assert tracked.frames.tolist() == list(range(FIRST, FIRST + T))
    assert load_output(output, fps=50.0).fps == 50.0
    elsewhere = write_output(tmp_path / "moved", *truth, tmp_path / "no_such_sequence")
    assert load_output(elsewhere).fps == 60.0  # sequence not reachable: the default
    assert "not reachable" in load_output(elsewhere).fps_source


def test_an_output_moved_with_its_sequence_finds_it_and_a_lost_one_keeps_its_rate(
        output, sequence, tmp_path, truth):
    """The report's path relative to the output finds a sequence moved with it; without the
    sequence, the rate the run recorded is used rather than the default."""
    project = tmp_path / "project"
    shutil.copytree(sequence, project / "tiny")
    out = write_output(project / "run", *truth, project / "tiny")
    report = json.loads((out / "report.json").read_text())
    report.update(sequence_from_output="../tiny", fps=float(FPS))
    (out / "report.json").write_text(json.dumps(report))
    moved = tmp_path / "renamed"
    project.rename(moved)
    tracked = load_output(moved / "run")
    assert tracked.sequence == moved / "run" / ".." / "tiny" and tracked.fps == FPS
    assert "sequence.toml" in tracked.fps_source
    shutil.rmtree(moved / "tiny")
    lost = load_output(moved / "run")
    assert lost.fps == FPS and "as the run recorded it" in lost.fps_source


def test_trc_reads_back_with_pose2sim_axes(output, truth, tmp_path):
    path = export(output, "trc", tmp_path / "out.trc")["path"]
    names, times, points, header = read_trc(path)
    expected = expected_markers(truth)
    assert names == MARKERS
    assert header["DataRate"] == FPS and header["Units"] == "m" and header["NumFrames"] == T
    np.testing.assert_allclose(times, np.arange(FIRST, FIRST + T) / FPS)
    world = points[..., [2, 0, 1]]  # (X, Y, Z)_trc = (y, z, x)_world, as joints_from_trc reads
    np.testing.assert_allclose(world, expected, atol=HALF_MM)  # NaN where NaN
    # by hand: plain string splitting of the file
    lines = path.read_text().splitlines()
    assert lines[0].split("\t")[0] == "PathFileType"
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    assert keys == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                    "OrigDataStartFrame", "OrigNumFrames"]
    assert float(values[0]) == FPS and int(values[3]) == len(MARKERS)
    assert int(values[6]) == FIRST  # OrigDataStartFrame: the first row's frame, from 0
    assert [line.split("\t")[0] for line in lines[5:7]] == ["1", "2"]  # rows, as Pose2Sim's
    assert lines[3].split("\t")[:3] == ["Frame#", "Time", "pelvis"]
    assert lines[4].split("\t")[2:5] == ["X1", "Y1", "Z1"]
    cells = lines[5 + 2].split("\t")
    x, y, z = expected[2, JOINT_NAMES.index("l_wrist")]
    j = 2 + 3 * JOINT_NAMES.index("l_wrist")
    assert [float(c) for c in cells[j:j + 3]] == pytest.approx([y, z, x], abs=1e-9)
    assert all(c == "" for c in lines[5 + MISSING_ROW].split("\t")[2:])  # empty, never 0
    partial = lines[5 + PARTIAL_ROW].split("\t")
    assert partial[2 + 3 * PARTIAL_JOINT:5 + 3 * PARTIAL_JOINT] == ["", "", ""]
    assert partial[2] != ""


def test_csv_reads_back(output, truth):
    path = export(output, "csv")["path"]
    assert path == output / "joints.csv"
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][:5] == ["frame", "time_s", "pelvis_x", "pelvis_y", "pelvis_z"]
    assert rows[0][2:] == [f"{m}_{a}" for m in MARKERS for a in "xyz"]
    assert len(rows) == T + 1
    data = np.array([[np.nan if c == "" else float(c) for c in row] for row in rows[1:]])
    np.testing.assert_array_equal(data[:, 0], np.arange(FIRST, FIRST + T))
    np.testing.assert_allclose(data[:, 1], data[:, 0] / FPS)
    np.testing.assert_allclose(data[:, 2:].reshape(T, -1, 3), expected_markers(truth),
                               atol=HALF_MM)
    assert all(c == "" for c in rows[1 + MISSING_ROW][2:])


def test_c3d_reads_back(output, truth, tmp_path):
    import ezc3d

    path = export(output, "c3d", tmp_path / "run.c3d")["path"]
    c3d = ezc3d.c3d(str(path))
    point = c3d["parameters"]["POINT"]
    assert list(point["LABELS"]["value"]) == MARKERS
    assert point["RATE"]["value"][0] == FPS and point["UNITS"]["value"] == ["mm"]
    points = c3d["data"]["points"][:3].transpose(2, 1, 0) / 1000.0  # (T, M, 3) metres
    expected = expected_markers(truth)
    np.testing.assert_allclose(points, expected, atol=HALF_MM)  # NaN exactly where missing
    residuals = c3d["data"]["meta_points"]["residuals"][0].T  # (T, M)
    np.testing.assert_array_equal(residuals < 0, np.isnan(expected).any(axis=-1))
    # by hand: the header words and the float data block
    raw = path.read_bytes()
    n_points, _, first, last = struct.unpack_from("<4H", raw, 2)
    scale, = struct.unpack_from("<f", raw, 12)
    data_start, = struct.unpack_from("<H", raw, 16)
    rate, = struct.unpack_from("<f", raw, 20)
    assert (n_points, first, last, scale, rate) == (len(MARKERS), FIRST + 1, FIRST + T, -1.0, FPS)
    block = np.frombuffer(raw, "<f4", T * len(MARKERS) * 4, 512 * (data_start - 1))
    block = block.reshape(T, len(MARKERS), 4)
    assert (block[MISSING_ROW, :, 3] == -1).all() and (block[MISSING_ROW, :, :3] == 0).all()
    np.testing.assert_allclose(block[0, :, :3], 1000 * expected[0], atol=0.5)


def read_bvh_by_hand(path):
    """A minimal BVH reader and forward kinematics, independent of eetrack.mocap.bvh.

    Returns {joint or "<parent>/End Site": (T, 3) world positions}, the frame time, the motion.
    """
    text = path.read_text()
    head, motion_text = text.split("MOTION")
    words = head.split()
    joints, stack, i = [], [], 0  # joints: (name, parent index, offset, channels)
    while i < len(words):
        word = words[i]
        if word in ("ROOT", "JOINT"):
            joints.append([words[i + 1], stack[-1] if stack else -1, None, []])
            i += 2
        elif word == "End":
            joints.append([f"{joints[stack[-1]][0]}/End Site", stack[-1], None, []])
            i += 2
        elif word == "{":
            stack.append(len(joints) - 1)
            i += 1
        elif word == "}":
            stack.pop()
            i += 1
        elif word == "OFFSET":
            joints[stack[-1]][2] = np.array([float(w) for w in words[i + 1:i + 4]])
            i += 4
        elif word == "CHANNELS":
            n = int(words[i + 1])
            joints[stack[-1]][3] = words[i + 2:i + 2 + n]
            i += 2 + n
        else:
            i += 1
    lines = motion_text.strip().splitlines()
    frame_time = float(lines[1].split(":")[1])
    motion = np.array([[float(v) for v in line.split()] for line in lines[2:]])

    def rotation(axis, degrees):
        c, s = np.cos(np.deg2rad(degrees)), np.sin(np.deg2rad(degrees))
        i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
        R = np.tile(np.eye(3), (len(degrees), 1, 1))
        R[:, i, i], R[:, i, j], R[:, j, i], R[:, j, j] = c, -s, s, c
        return R

    world_R, world_p, column = {}, {}, 0
    for k, (_, parent, offset, channels) in enumerate(joints):
        R = np.tile(np.eye(3), (len(motion), 1, 1))
        local = np.tile(offset, (len(motion), 1))
        for channel in channels:
            values = motion[:, column]
            column += 1
            if channel.endswith("rotation"):
                R = R @ rotation(channel[0], values)
            else:
                local[:, "XYZ".index(channel[0])] += values
        if parent < 0:
            world_R[k], world_p[k] = R, local
        else:
            world_p[k] = world_p[parent] + np.einsum("tab,tb->ta", world_R[parent], local)
            world_R[k] = world_R[parent] @ R
    assert column == motion.shape[1]
    return {joints[k][0]: world_p[k] for k in world_p}, frame_time, motion


BVH_POINTS = {"pelvis": "pelvis", "thorax": "thorax", "head": "thorax/End Site",
              **{f"{s}_{j}": f"{s}_{j}" for s in "lr" for j in ("shoulder", "elbow", "hip",
                                                               "knee")},
              **{f"{s}_wrist": f"{s}_elbow/End Site" for s in "lr"},
              **{f"{s}_ankle": f"{s}_knee/End Site" for s in "lr"}}


def bvh_joints(path):
    """The 15 joints of an exported BVH by the reader above, metres, Z-up world."""
    positions, frame_time, motion = read_bvh_by_hand(path)
    yup_cm = np.stack([positions[BVH_POINTS[name]] for name in JOINT_NAMES], axis=1)
    x, y, z = np.moveaxis(yup_cm / 100.0, -1, 0)
    return np.stack([x, -z, y], axis=-1), frame_time, motion  # (X, Y, Z)_bvh = (x, z, -y)


def test_bvh_forward_kinematics_reproduces_every_joint(output, truth, tmp_path):
    result = export(output, "bvh", tmp_path / "run.bvh")
    joints, frame_time, motion = bvh_joints(result["path"])
    assert frame_time == pytest.approx(1 / FPS) and motion.shape[0] == T
    tracked = np.isfinite(truth[0]).all(axis=(1, 2))
    error = np.linalg.norm(joints[tracked] - truth[0][tracked], axis=-1)
    assert error.max() < 5e-3, error.max()
    assert error.max() < 1e-5  # the bones keep the tracker's lengths: exact up to the digits
    assert result["max_error_mm"] == pytest.approx(1000 * error.max(), abs=1e-3)
    # frames not tracked hold the last tracked pose
    np.testing.assert_array_equal(motion[MISSING_ROW], motion[MISSING_ROW - 1])
    np.testing.assert_array_equal(motion[PARTIAL_ROW], motion[PARTIAL_ROW - 1])
    # unwrapped angles: the heading passes 180 degrees without a jump
    assert np.abs(np.diff(motion[:, 3:], axis=0)).max() < 90
    text = result["path"].read_text()
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" in text
    assert "ROOT pelvis" in text and text.count("End Site") == 5


def test_bvh_of_random_poses_with_arms_overhead(tmp_path, sequence):
    rng = np.random.default_rng(4)
    poses = np.tile(make_pose(), (40, 1))
    poses[:, 6:] = rng.uniform(-0.6, 0.6, size=(40, N_DOF - 6))
    poses[:, 3:6] = rng.uniform(-np.pi, np.pi, size=(40, 3))
    poses[::3, DOF_INDEX["l_shoulder_flexion"]] = np.pi  # straight up: opposite the rest pose
    poses[1::3, DOF_INDEX["r_shoulder_abduction"]] = np.pi
    joints = forward_kinematics(poses, SHAPE)
    ends = np.zeros((40, 4, 2, 3))
    out = write_output(tmp_path / "random", joints, ends, sequence)
    result = export(out, "bvh")
    found, _, _ = bvh_joints(result["path"])
    assert np.linalg.norm(found - joints, axis=-1).max() < 1e-5
    assert result["max_error_mm"] < 0.01


def test_the_overlay_video_decodes(output, tmp_path):
    result = export_video(output, tmp_path / "overlay.mp4", progress=False)
    assert result["codec"] in {c for c, _ in CODECS} and result["frames"] == T
    capture = cv2.VideoCapture(str(result["path"]))
    frames = []
    while True:
        ok, image = capture.read()
        if not ok:
            break
        frames.append(image)
    capture.release()
    assert len(frames) == T
    assert frames[0].shape[0] % 2 == 0 and frames[0].shape[1] % 2 == 0
    assert frames[0].std() > 1  # something was drawn on the grey images
    avi = export_video(output, tmp_path / "overlay.avi", groundtruth=False, progress=False)
    assert avi["codec"] == "MJPG" and cv2.VideoCapture(str(avi["path"])).isOpened()


@pytest.mark.parametrize("status, message", [("running", "not 'complete'"),
                                             (None, "not 'complete'")])
def test_a_partial_run_is_refused(status, message, truth, sequence, tmp_path, capsys):
    out = write_output(tmp_path / "partial", *truth, sequence, status=status)
    for fmt in ("trc", "video"):
        assert main(["export", str(out), "--format", fmt]) == 2
        err = capsys.readouterr().err
        assert message in err and "report.json" in err and "Traceback" not in err
    assert not (out / "joints.trc").exists()


def test_bad_exports_get_one_clear_message(output, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    cases = [(["export", str(tmp_path / "empty"), "--format", "csv"], "report.json"),
             (["export", str(output), "--format", "csv", "--out", str(tmp_path / "no/x.csv")],
              "no such folder"),
             (["export", str(output), "--format", "video", "--out", str(tmp_path / "x.gif")],
              ".mp4"),
             (["export", str(output), "--format", "trc", "--fps", "0"], "--fps")]
    cases += [(["export", str(output), "--format", fmt, "--sequence", str(tmp_path / "nope")],
               "no such sequence folder") for fmt in ("trc", "c3d", "csv", "bvh")]
    cases += [(["export", str(output), "--format", "trc", "--out", str(tmp_path / "x.c3d")],
               "a TRC file needs the suffix .trc")]
    for args, message in cases:
        assert main(args) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
    with pytest.raises(ExportError, match="unknown export format"):
        export(output, "fbx")


QUICK = 'particles = 60\nlayers = 2\n[chamfer]\nedge_points = 30\n'


def test_export_a_tracking_run_from_the_command_line(small_sequence, tmp_path, capsys):
    config = tmp_path / "quick.toml"
    config.write_text(QUICK)
    run = tmp_path / "run"
    assert main(["track", str(small_sequence), "--out", str(run), "--frames", "2:6",
                 "--config", str(config), "--no-figures"]) == 0
    with np.load(run / "joints.npz") as data:
        joints = data["joints"]
    capsys.readouterr()
    for fmt in ("trc", "c3d", "bvh", "csv", "video"):
        assert main(["export", str(run), "--format", fmt]) == 0, capsys.readouterr().err
        printed = capsys.readouterr().out
        assert "wrote" in printed and "4 frames at 60 fps" in printed
    found, _, _ = bvh_joints(run / "joints.bvh")
    assert np.linalg.norm(found - joints, axis=-1).max() < 5e-3
    _, _, points, _ = read_trc(run / "joints.trc")
    np.testing.assert_allclose(points[..., [2, 0, 1]], joints, atol=HALF_MM)
    video = next(run.glob("overlay.*"))
    capture = cv2.VideoCapture(str(video))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
