"""2D keypoints: layouts and their 15 joints, OpenPose JSON folders, keypoints2d.npz."""

import json
from pathlib import Path

import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES, J
from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.keypoints import (
    KeypointError,
    Keypoints2D,
    detected_frames,
    load_keypoints,
    read_openpose_folder,
    save_keypoints,
    to_joints15,
)

CAMERAS = ("cam01", "cam02")

#: Per layout, joint -> keypoint index (or pair of indices whose mean it is; None: missing),
#: written from the detectors' documentation, independently of the module's tables.
EXPECTED_SOURCES = {
    "body_25": dict(pelvis=8, thorax=1, l_shoulder=5, l_elbow=6, l_wrist=7, r_shoulder=2,
                    r_elbow=3, r_wrist=4, l_hip=12, l_knee=13, l_ankle=14, r_hip=9, r_knee=10,
                    r_ankle=11, head=None),
    "body_25b": dict(pelvis=(11, 12), thorax=17, l_shoulder=5, l_elbow=7, l_wrist=9,
                     r_shoulder=6, r_elbow=8, r_wrist=10, l_hip=11, l_knee=13, l_ankle=15,
                     r_hip=12, r_knee=14, r_ankle=16, head=18),
    "coco_17": dict(pelvis=(11, 12), thorax=(5, 6), l_shoulder=5, l_elbow=7, l_wrist=9,
                    r_shoulder=6, r_elbow=8, r_wrist=10, l_hip=11, l_knee=13, l_ankle=15,
                    r_hip=12, r_knee=14, r_ankle=16, head=None),
    "halpe_26": dict(pelvis=19, thorax=18, l_shoulder=5, l_elbow=7, l_wrist=9, r_shoulder=6,
                     r_elbow=8, r_wrist=10, l_hip=11, l_knee=13, l_ankle=15, r_hip=12,
                     r_knee=14, r_ankle=16, head=17),
    "blazepose_33": dict(pelvis=(23, 24), thorax=(11, 12), l_shoulder=11, l_elbow=13,
                         l_wrist=15, r_shoulder=12, r_elbow=14, r_wrist=16, l_hip=23, l_knee=25,
                         l_ankle=27, r_hip=24, r_knee=26, r_ankle=28, head=None),
}

#: A standing person facing the camera (pixels, y down), in OpenPose names. BODY_25's Neck is the
#: shoulders' midpoint; BODY_25B's lies above it, at the base of the neck.
PERSON = {
    "Head": (300, 90), "Nose": (300, 140), "LEye": (310, 130), "REye": (290, 130),
    "LEar": (322, 135), "REar": (278, 135), "Neck25": (300, 210), "Neck25b": (300, 185),
    "LShoulder": (350, 210), "RShoulder": (250, 210), "LElbow": (365, 300),
    "RElbow": (235, 300), "LWrist": (370, 380), "RWrist": (230, 380), "MidHip": (300, 400),
    "LHip": (330, 400), "RHip": (270, 400), "LKnee": (332, 520), "RKnee": (268, 520),
    "LAnkle": (334, 640), "RAnkle": (266, 640), "LBigToe": (345, 665), "RBigToe": (255, 665),
    "LSmallToe": (355, 660), "RSmallToe": (245, 660), "LHeel": (332, 655), "RHeel": (268, 655),
}


def openpose_person(layout, rng, shift=(0.0, 0.0), confidence=0.8):
    """A BODY_25 or BODY_25B person as (25, 3) x, y, confidence, with 2 px noise."""
    neck = "Neck25" if layout == "body_25" else "Neck25b"
    xy = np.array([PERSON[neck if n == "Neck" else n] for n in LAYOUTS[layout]], float)
    xy += np.asarray(shift) + rng.normal(0, 2.0, xy.shape)
    return np.column_stack([xy, np.full(len(xy), confidence)])


def write_frame(path, people):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(
        {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d":
                                     np.asarray(p).ravel().tolist()} for p in people]}))


def write_sequence(root, frames, folder="{cam}_json", name="{cam}.{t:04d}.json"):
    """``frames[c][t]`` (lists of people) written as one JSON folder per camera."""
    for c, camera_frames in enumerate(frames):
        cam = CAMERAS[c]
        for t, people in enumerate(camera_frames):
            write_frame(root / folder.format(cam=cam, c=c) / name.format(cam=cam, t=t), people)
    return root


def random_keypoints(rng, layout="coco_17", shape=(3, 2, 2), absent=0.2):
    """A :class:`Keypoints2D` of random detections, some keypoints absent."""
    names = LAYOUTS[layout]
    xy = rng.uniform(0, 1000, (*shape, len(names), 2))
    confidence = rng.uniform(0.05, 1.0, (*shape, len(names)))
    gone = rng.random(confidence.shape) < absent
    xy[gone] = np.nan
    confidence[gone] = 0.0
    return Keypoints2D(xy, confidence, layout, names, CAMERAS[: shape[1]], "openpose")


# ------------------------------------------------------------------------------ layouts, joints
def test_layout_tables_have_the_documented_keypoints():
    assert {k: len(v) for k, v in LAYOUTS.items()} == {
        "body_25": 25, "body_25b": 25, "coco_17": 17, "halpe_26": 26, "blazepose_33": 33}
    assert all(len(set(names)) == len(names) for names in LAYOUTS.values())
    assert LAYOUTS["body_25"][1] == "Neck" and LAYOUTS["body_25"][8] == "MidHip"
    assert LAYOUTS["body_25"][24] == "RHeel"
    assert LAYOUTS["body_25b"][17:19] == ("Neck", "Head") and LAYOUTS["body_25b"][0] == "Nose"
    assert LAYOUTS["halpe_26"][17:20] == ("Head", "Neck", "Hip")
    assert LAYOUTS["halpe_26"][:17] == LAYOUTS["body_25b"][:17]
    assert LAYOUTS["coco_17"][15:] == ("left_ankle", "right_ankle")
    assert LAYOUTS["blazepose_33"][9:11] == ("mouth_left", "mouth_right")
    assert LAYOUTS["blazepose_33"][31:] == ("left_foot_index", "right_foot_index")


@pytest.mark.parametrize("layout", sorted(EXPECTED_SOURCES))
def test_to_joints15_recovers_known_joint_positions(layout):
    rng = np.random.default_rng(len(layout))
    joints = rng.uniform(0, 1000, (len(JOINT_NAMES), 2))  # the true 15 joints, pixels
    n = len(LAYOUTS[layout])
    keypoints = rng.uniform(0, 1000, (n, 2))  # other keypoints anywhere
    confidence = rng.uniform(0.2, 1.0, n)
    sources = EXPECTED_SOURCES[layout]
    for joint, source in sources.items():
        if isinstance(source, int):
            keypoints[source] = joints[J[joint]]
    kp = Keypoints2D(keypoints[None, None, None], confidence[None, None, None], layout,
                     LAYOUTS[layout], ("cam01",), "test")
    xy15, confidence15 = to_joints15(kp)
    assert xy15.shape == (1, 1, 1, 15, 2) and confidence15.shape == (1, 1, 1, 15)
    for joint, source in sources.items():
        j = J[joint]
        if source is None:  # no head top in this layout: missing, not invented
            assert confidence15[0, 0, 0, j] == 0 and np.isnan(xy15[0, 0, 0, j]).all()
        elif isinstance(source, int):
            np.testing.assert_allclose(xy15[0, 0, 0, j], joints[j])
            assert confidence15[0, 0, 0, j] == confidence[source]
        else:  # the mean of the two hips / shoulders, the weaker confidence
            np.testing.assert_allclose(xy15[0, 0, 0, j], keypoints[list(source)].mean(axis=0))
            assert confidence15[0, 0, 0, j] == confidence[list(source)].min()


def test_a_mean_joint_with_an_absent_part_is_missing():
    rng = np.random.default_rng(1)
    kp = random_keypoints(rng, absent=0.0)
    xy, confidence = np.array(kp.xy), np.array(kp.confidence)
    xy[0, 0, 0, 11] = np.nan  # left hip
    confidence[0, 0, 0, 11] = 0.0
    kp = Keypoints2D(xy, confidence, kp.layout, kp.names, kp.camera_names, kp.detector)
    xy15, confidence15 = to_joints15(kp)
    for joint in ("pelvis", "l_hip"):
        assert confidence15[0, 0, 0, J[joint]] == 0 and np.isnan(xy15[0, 0, 0, J[joint]]).all()
    assert confidence15[0, 0, 0, J["r_hip"]] > 0 and confidence15[0, 0, 1, J["pelvis"]] > 0


# --------------------------------------------------------------------------------- Keypoints2D
def test_keypoints2d_validates_shapes_names_and_confidences():
    rng = np.random.default_rng(2)
    kp = random_keypoints(rng)
    assert (kp.n_frames, kp.n_cameras, kp.n_people) == (3, 2, 2)
    args = (kp.layout, kp.names, kp.camera_names, kp.detector)
    with pytest.raises(KeypointError, match="confidence must have shape"):
        Keypoints2D(kp.xy, kp.confidence[..., :5], *args)
    with pytest.raises(KeypointError, match="names are not those of layout"):
        Keypoints2D(kp.xy, kp.confidence, kp.layout, kp.names[::-1], *args[2:])
    with pytest.raises(KeypointError, match="unknown keypoint layout"):
        Keypoints2D(kp.xy, kp.confidence, "body_99", *args[1:])
    with pytest.raises(KeypointError, match="2 cameras in xy but 1 names"):
        Keypoints2D(kp.xy, kp.confidence, kp.layout, kp.names, ("cam01",), kp.detector)
    with pytest.raises(KeypointError, match=r"lie in \[0, 1\]"):
        Keypoints2D(kp.xy, kp.confidence * 2, *args)
    nan_but_confident = np.where(kp.confidence == 0, 0.5, kp.confidence)
    with pytest.raises(KeypointError, match="0 exactly where xy is not finite"):
        Keypoints2D(kp.xy, nan_but_confident, *args)


def test_most_confident_person_picks_per_frame_and_camera():
    rng = np.random.default_rng(3)
    kp = random_keypoints(rng, absent=0.0)
    confidence = np.array(kp.confidence)
    confidence[0, 0, 1] = 1.0  # person 1 is the best in (0, 0)
    confidence[1, 1, 0] = 1.0  # person 0 in (1, 1)
    kp = Keypoints2D(kp.xy, confidence, kp.layout, kp.names, kp.camera_names, kp.detector)
    best = kp.most_confident_person()
    assert best.xy.shape == (3, 2, 1, 17, 2)
    np.testing.assert_array_equal(best.xy[0, 0, 0], kp.xy[0, 0, 1])
    np.testing.assert_array_equal(best.xy[1, 1, 0], kp.xy[1, 1, 0])
    means = kp.confidence.mean(axis=-1).max(axis=-1)
    np.testing.assert_allclose(best.confidence.mean(axis=-1)[:, :, 0], means)


# ------------------------------------------------------------------------------------ npz file
def test_save_and_load_round_trip(tmp_path):
    kp = random_keypoints(np.random.default_rng(4), layout="halpe_26")
    path = save_keypoints(tmp_path / "keypoints2d.npz", kp)
    save_keypoints(path, kp)  # overwriting is fine
    back = load_keypoints(path)
    np.testing.assert_array_equal(back.xy, kp.xy)  # NaN where absent, on both sides
    np.testing.assert_array_equal(back.confidence, kp.confidence)
    assert (back.layout, back.names, back.camera_names, back.detector) == (
        "halpe_26", LAYOUTS["halpe_26"], CAMERAS, "openpose")
    assert [p.name for p in tmp_path.iterdir()] == ["keypoints2d.npz"]  # no temporary left


def test_a_detection_of_some_frames_says_which(tmp_path):
    kp = random_keypoints(np.random.default_rng(6))
    whole = save_keypoints(tmp_path / "whole.npz", kp)
    assert detected_frames(whole).tolist() == [True] * kp.n_frames  # an import: every frame
    part = save_keypoints(tmp_path / "part.npz", kp, detected=[True, False, True])
    assert detected_frames(part).tolist() == [True, False, True]
    np.testing.assert_array_equal(load_keypoints(part).xy, kp.xy)  # read as any other file
    save_keypoints(tmp_path / "short.npz", kp, detected=[True, False])
    with pytest.raises(KeypointError, match="'detected' must be 3 booleans"):
        detected_frames(tmp_path / "short.npz")
    with pytest.raises(KeypointError, match="no such keypoint file"):
        detected_frames(tmp_path / "absent.npz")


def test_load_keypoints_names_the_file_of_a_bad_npz(tmp_path):
    path = save_keypoints(tmp_path / "keypoints2d.npz", random_keypoints(np.random.default_rng(5)))
    data = path.read_bytes()
    (tmp_path / "truncated.npz").write_bytes(data[: len(data) // 2])
    (tmp_path / "garbage.npz").write_bytes(b"not an npz file at all" * 10)
    with open(tmp_path / "array.npz", "wb") as f:
        np.save(f, np.zeros(3))
    np.savez(tmp_path / "noxy.npz", confidence=np.zeros((1, 1, 1, 17)))
    np.savez(tmp_path / "nometa.npz", xy=np.zeros((1, 1, 1, 17, 2)),
             confidence=np.zeros((1, 1, 1, 17)), metadata=np.array("{not json"))
    for name, message in [("truncated.npz", "not a readable .npz"),
                          ("garbage.npz", "not a readable .npz"),
                          ("array.npz", "a single .npy array"),
                          ("noxy.npz", r"missing array\(s\) \['xy', 'metadata'\]"),
                          ("nometa.npz", "malformed metadata"),
                          ("absent.npz", "no such keypoint file")]:
        with pytest.raises(KeypointError, match=message) as err:
            load_keypoints(tmp_path / name)
        assert str(err.value).startswith(str(tmp_path / name))


# ------------------------------------------------------------------------------ OpenPose JSON
def two_camera_frames(rng):
    """2 cameras x 3 frames: camera 0 sees nobody in frame 1, camera 1 two people in frame 2."""
    frames = [[[openpose_person("body_25b", rng)] for _ in range(3)] for _ in CAMERAS]
    frames[0][1] = []
    frames[1][2].append(openpose_person("body_25b", rng, shift=(400, 0), confidence=0.6))
    frames[0][0][0][3, 2] = 0.0  # an undetected keypoint (LEar)
    return frames


@pytest.mark.parametrize(("folder", "name"), [
    ("{cam}_json", "{cam}.{t:04d}.json"),  # Pose2Sim
    ("{cam}", "{cam}_{t:012d}_keypoints.json"),  # OpenPose, folders named like the cameras
    ("view_{c}", "img_{t}0_keypoints.json"),  # no camera names: the sorted folders, in order
])
def test_read_openpose_folder(tmp_path, folder, name):
    rng = np.random.default_rng(6)
    frames = two_camera_frames(rng)
    root = write_sequence(tmp_path / "pose", frames, folder, name)
    kp = read_openpose_folder(root, CAMERAS)
    assert kp.layout == "body_25b" and kp.camera_names == CAMERAS
    assert kp.xy.shape == (3, 2, 2, 25, 2) and kp.detector == "openpose"
    for c in range(2):
        for t in range(3):
            for m, person in enumerate(frames[c][t]):
                present = person[:, 2] > 0
                np.testing.assert_allclose(kp.xy[t, c, m][present], person[present, :2])
                np.testing.assert_allclose(kp.confidence[t, c, m], person[:, 2])
    assert np.isnan(kp.xy[0, 0, 0, 3]).all() and kp.confidence[0, 0, 0, 3] == 0
    assert (kp.confidence[1, 0] == 0).all() and np.isnan(kp.xy[1, 0]).all()  # nobody
    assert (kp.confidence[:2, :, 1] == 0).all()  # the second person only in frame 2, camera 1
    assert (kp.confidence[2, 1, 1] == 0.6).all()


def test_frames_are_ordered_by_number_and_the_first_file_is_frame_0(tmp_path):
    rng = np.random.default_rng(7)
    people = {number: openpose_person("body_25b", rng, shift=(number, 0))
              for number in (9, 10, 110)}
    for cam in CAMERAS:
        for number, person in people.items():
            write_frame(tmp_path / cam / f"{cam}_{number}.json", [person])
    kp = read_openpose_folder(tmp_path, CAMERAS)
    assert kp.n_frames == 3
    for t, number in enumerate((9, 10, 110)):  # 9 < 10 < 110, not "10" < "110" < "9"
        np.testing.assert_allclose(kp.xy[t, 1, 0], people[number][:, :2])
    assert read_openpose_folder(tmp_path, CAMERAS, n_frames=2).n_frames == 2


@pytest.mark.parametrize("layout", ["body_25", "body_25b"])
def test_auto_layout_tells_body_25_from_body_25b(tmp_path, layout):
    rng = np.random.default_rng(8)
    frames = [[[openpose_person(layout, rng, shift=rng.uniform(-50, 50, 2))] for _ in range(5)]
              for _ in CAMERAS]
    root = write_sequence(tmp_path, frames)
    assert read_openpose_folder(root, CAMERAS).layout == layout
    other = "body_25b" if layout == "body_25" else "body_25"
    assert read_openpose_folder(root, CAMERAS, layout=other).layout == other  # explicit wins


@pytest.mark.parametrize(("count", "layout"), [(17, "coco_17"), (26, "halpe_26"),
                                               (33, "blazepose_33")])
def test_auto_layout_by_keypoint_count(tmp_path, count, layout):
    rng = np.random.default_rng(count)
    frames = [[[np.column_stack([rng.uniform(0, 500, (count, 2)), np.ones(count)])]]
              for _ in CAMERAS]
    kp = read_openpose_folder(write_sequence(tmp_path, frames), CAMERAS)
    assert kp.layout == layout and kp.names == LAYOUTS[layout]


# ------------------------------------------------------------------------------ reader errors
def test_a_camera_with_fewer_files_is_named(tmp_path):
    rng = np.random.default_rng(9)
    frames = [[[openpose_person("body_25b", rng)] for _ in range(n)] for n in (3, 2)]
    root = write_sequence(tmp_path, frames)
    with pytest.raises(KeypointError, match=r"2 \.json files, expected 3") as err:
        read_openpose_folder(root, CAMERAS)
    assert str(err.value).startswith(str(root / "cam02_json"))
    with pytest.raises(KeypointError, match=r"cam01_json: 3 \.json files, expected 4 \(n_frames"):
        read_openpose_folder(root, CAMERAS, n_frames=4)


def test_a_truncated_json_file_is_named(tmp_path):
    rng = np.random.default_rng(10)
    root = write_sequence(tmp_path, [[[openpose_person("body_25b", rng)]] * 2 for _ in CAMERAS])
    bad = root / "cam02_json" / "cam02.0001.json"
    bad.write_text(bad.read_text()[:200])
    with pytest.raises(KeypointError, match="not a readable JSON file") as err:
        read_openpose_folder(root, CAMERAS)
    assert str(err.value).startswith(str(bad))


def test_unknown_and_inconsistent_keypoint_counts_are_named(tmp_path):
    frames = [[[np.ones((19, 3))]] for _ in CAMERAS]
    root = write_sequence(tmp_path / "a", frames)
    with pytest.raises(KeypointError, match="19 keypoints per person fit no layout") as err:
        read_openpose_folder(root, CAMERAS)
    assert str(err.value).startswith(str(root / "cam01_json" / "cam01.0000.json"))
    root = write_sequence(tmp_path / "b", [[[np.ones((17, 3))]], [[np.ones((26, 3))]]])
    with pytest.raises(KeypointError, match="26 keypoints per person, expected 17"):
        read_openpose_folder(root, CAMERAS)
    with pytest.raises(KeypointError, match="17 keypoints per person, expected 25"):
        read_openpose_folder(root, CAMERAS, layout="body_25")


def test_camera_folders_that_cannot_be_matched(tmp_path):
    rng = np.random.default_rng(11)
    root = write_sequence(tmp_path, [[[openpose_person("body_25b", rng)]] for _ in CAMERAS],
                          folder="view_{c}")
    with pytest.raises(KeypointError, match="2 sub-folders for 3 cameras"):
        read_openpose_folder(root, ("a", "b", "c"))
    (root / "view_0").rename(root / "cam01")
    with pytest.raises(KeypointError, match=r"for cameras \['cam02'\]"):
        read_openpose_folder(root, CAMERAS)
    with pytest.raises(KeypointError, match="no such keypoint folder"):
        read_openpose_folder(tmp_path / "nowhere", CAMERAS)


def test_nobody_detected_needs_an_explicit_layout(tmp_path):
    root = write_sequence(tmp_path, [[[], []] for _ in CAMERAS])
    with pytest.raises(KeypointError, match="nobody detected"):
        read_openpose_folder(root, CAMERAS)
    kp = read_openpose_folder(root, CAMERAS, layout="coco_17")
    assert kp.xy.shape == (2, 2, 0, 17, 2)


# ---------------------------------------------------------------------------------- real data
@pytest.fixture
def pose2sim_openpose(shared_data) -> Path:
    root = shared_data / "pose2sim-balancing" / "reference" / "openpose-2d"
    if not root.is_dir():
        pytest.skip(f"Pose2Sim OpenPose keypoints not found at {root}")
    return root


def test_real_pose2sim_keypoints(pose2sim_openpose):
    kp = read_openpose_folder(pose2sim_openpose, ("cam01", "cam02", "cam03", "cam04"))
    assert kp.layout == "body_25b"
    assert (kp.n_frames, kp.n_cameras) == (100, 4)
    best = kp.most_confident_person()
    names = LAYOUTS["body_25b"]
    torso = [names.index(n) for n in ("LShoulder", "RShoulder", "LHip", "RHip")]
    assert np.mean(best.confidence[:, :, 0, torso].mean(axis=-1) > 0.5) > 0.8
    head, nose = best.xy[:, :, 0, names.index("Head")], best.xy[:, :, 0, names.index("Nose")]
    both = np.isfinite(head[..., 1]) & np.isfinite(nose[..., 1])
    assert both.mean() > 0.8 and np.mean(head[both, 1] < nose[both, 1]) > 0.9


# ------------------------------------------------------------ frame numbers (issue 34)
def test_a_camera_missing_a_frame_number_stays_in_step(tmp_path):
    """cam02 lacks 0005 but has 0010 (as many files as cam01, 0000-0009): aligned by number."""
    rng = np.random.default_rng(21)
    people = {t: openpose_person("body_25b", rng, shift=(10.0 * t, 0)) for t in range(11)}
    for t in range(10):
        write_frame(tmp_path / "cam01_json" / f"cam01.{t:04d}.json", [people[t]])
    for t in [*range(5), *range(6, 11)]:
        write_frame(tmp_path / "cam02_json" / f"cam02.{t:04d}.json", [people[t]])
    with pytest.warns(UserWarning) as caught:
        kp = read_openpose_folder(tmp_path, CAMERAS)
    messages = [str(w.message) for w in caught]
    assert any("cam02_json: no keypoint file for frame number 5;" in m for m in messages)
    assert any("cam02_json: keypoint files after frame number 9 left out" in m for m in messages)
    assert all("\n" not in m for m in messages) and not any("cam01_json" in m for m in messages)
    assert kp.n_frames == 10
    assert np.all(kp.confidence[5, 1] == 0)  # no detection where the file is missing
    for t in (4, 6, 9):  # after the gap, cam02 still shows the frame of its number
        np.testing.assert_allclose(kp.xy[t, 1, 0], people[t][:, :2])
        np.testing.assert_allclose(kp.xy[t, 0, 0], people[t][:, :2])


def test_a_deeply_nested_json_keypoint_file_is_named(tmp_path):
    rng = np.random.default_rng(22)
    root = write_sequence(tmp_path, [[[openpose_person("body_25b", rng)]] * 2 for _ in CAMERAS])
    bad = root / "cam01_json" / "cam01.0001.json"
    bad.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(KeypointError, match="nested too deeply") as err:
        read_openpose_folder(root, CAMERAS)
    assert str(err.value).startswith(str(bad))
