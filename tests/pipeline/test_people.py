"""``--people all``: several people tracked end to end, with their identities and scores."""

import json

import cv2
import numpy as np
import pytest

from eetrack.cli import main
from eetrack.geometry.body import forward_kinematics
from eetrack.inference.tracker import TrackConfig
from eetrack.io.keypoints import Keypoints2D, save_keypoints
from eetrack.pipeline.run import run_sequence
from eetrack.reporting.people_overlays import person_color
from eetrack.synthetic.crowd import crossing_walks, synthesize_people
from eetrack.synthetic.detections import simulated_people_keypoints
from eetrack.synthetic.gait import GaitParameters, walking_poses
from eetrack.synthetic.sequences import default_cameras

FRAMES = 14
#: a quick tracker: the test is of the people machinery, not of the filter's accuracy
CONFIG = TrackConfig(particles=150, layers=3, init="auto")


def _people(n, seed):
    rng = np.random.default_rng(seed)
    walks = []
    for _ in range(n):
        poses, shape = walking_poses(GaitParameters.random(rng), FRAMES + 60, 60.0, rng)
        walks.append(forward_kinematics(poses, shape))
    return crossing_walks(walks, FRAMES)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """Two people in 4 small cameras, with their simulated detections."""
    root = tmp_path_factory.mktemp("people")
    people = _people(2, 21)
    cameras = default_cameras(4, size=(320, 240))
    path = synthesize_people(root / "scene", people, 60.0, cameras, seed=21)
    keypoints = simulated_people_keypoints(people, cameras, np.random.default_rng(22))
    return path, people, save_keypoints(root / "keypoints.npz", keypoints), keypoints


def test_two_people_are_tracked_with_their_identities(scene, tmp_path, capsys):
    path, _, keypoints, _ = scene
    report = run_sequence(path, CONFIG, tmp_path / "out", keypoints=keypoints, people="all",
                          figures=True, progress=False)
    assert [p["id"] for p in report["people"]] == [1, 2]
    overlays = sorted((tmp_path / "out" / "overlays").glob("overlay_*.png"))
    assert len(overlays) == 6  # the people's colours: tests/reporting/test_people_overlays.py
    middle = cv2.imread(str(overlays[3])).astype(int)
    for pid in (1, 2):
        assert (np.abs(middle - person_color(pid)).max(axis=2) < 40).sum() > 30
    arrays = np.load(tmp_path / "out" / "joints.npz")
    assert arrays["joints"].shape == (2, FRAMES, 15, 3)
    assert arrays["person_ids"].tolist() == [1, 2]
    for person, joints in zip(report["people"], arrays["joints"], strict=True):
        tracked = np.isfinite(joints).all(axis=(1, 2))
        first, last = person["tracked_frames"]
        assert np.flatnonzero(tracked).tolist() == list(range(first, last + 1))
        one = np.load(tmp_path / "out" / person["folder"] / "joints.npz")  # a one-person run
        np.testing.assert_array_equal(one["joints"], joints[first:last + 1])
        own = json.loads((tmp_path / "out" / person["folder"] / "report.json").read_text())
        for restarts in ("lost_frames", "limb_restarted_frames"):
            assert person[restarts] == own[restarts]
    scores = report["scores"]
    assert sorted(s["truth_id"] for s in scores) == [0, 1]
    for s in scores:
        assert s["identity_switch_frames"] == 0
        assert s["mean_error_mm"] < 60
    assert main(["evaluate", str(tmp_path / "out"), str(path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert [s["mean_error_mm"] for s in printed["people"]] == [s["mean_error_mm"] for s in scores]
    assert main(["export", str(tmp_path / "out"), "--format", "trc"]) == 2
    assert "a run of several people" in capsys.readouterr().err


def _only(keypoints: Keypoints2D, keep) -> Keypoints2D:
    """The detections with those where ``keep(t, c, m)`` is False removed."""
    xy, conf = keypoints.xy.copy(), keypoints.confidence.copy()
    for t, c, m in np.ndindex(conf.shape[:3]):
        if not keep(t, c, m):
            xy[t, c, m], conf[t, c, m] = np.nan, 0.0
    return Keypoints2D(xy, conf, keypoints.layout, keypoints.names, keypoints.camera_names,
                       keypoints.detector)


def _owner(keypoints, people, cameras, t, c, m):
    """Which person the simulated detection (t, c, m) is (-1: padding)."""
    if keypoints.confidence[t, c, m].max() == 0:
        return -1
    xy = keypoints.xy[t, c, m][~np.isnan(keypoints.xy[t, c, m, :, 0])]
    d = [np.min(np.linalg.norm(cameras[c].project(people[p, t])[:, None] - xy[None], axis=-1),
                axis=0).mean() for p in range(len(people))]
    return int(np.argmin(d))


def test_a_person_seen_by_one_camera_is_not_started_and_the_report_says_so(scene, tmp_path):
    path, people, _, keypoints = scene
    cameras = default_cameras(4, size=(320, 240))
    only_one = _only(keypoints, lambda t, c, m: c == 0 or
                     _owner(keypoints, people, cameras, t, c, m) != 1)
    report = run_sequence(path, CONFIG, tmp_path / "out",
                          keypoints=save_keypoints(tmp_path / "k.npz", only_one), people="all",
                          figures=False, progress=False)
    assert len(report["people"]) == 1 and report["scores"][0]["truth_id"] == 0
    said = [note for note in report["notes"] if "seen by one camera only" in note]
    assert len(said) == 1
    seen_alone = int(said[0].split(" frames")[0].removeprefix("in "))
    part = run_sequence(path, CONFIG, tmp_path / "part", frames=lambda n: range(2, 6),
                        keypoints=tmp_path / "k.npz", people="all", figures=False,
                        progress=False)
    counted = [note for note in part["notes"] if "seen by one camera only" in note]
    assert seen_alone > 4 and counted and counted[0].startswith("in 4 frames")  # the run's only


def test_nobody_is_one_line_and_one_person_is_one_person(scene, tmp_path, capsys):
    path, people, _, keypoints = scene
    nobody = _only(keypoints, lambda t, c, m: False)
    args = ["track", str(path), "--out", str(tmp_path / "none"), "--people", "all",
            "--keypoints", str(save_keypoints(tmp_path / "none.npz", nobody))]
    assert main(args) == 2
    assert "nobody to track" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()
    cameras = default_cameras(4, size=(320, 240))
    alone = synthesize_people(tmp_path / "alone", people, 60.0, cameras, seed=21, alone=0)
    single = simulated_people_keypoints(people[:1], cameras, np.random.default_rng(3))
    report = run_sequence(alone, CONFIG, tmp_path / "one",
                          keypoints=save_keypoints(tmp_path / "one.npz", single),
                          people="all", figures=False, progress=False)
    assert len(report["people"]) == 1  # no ghosts
    assert report["scores"][0]["truth_id"] == 0  # scored against the sequence's groundtruth.npz


def test_a_person_entering_in_the_last_frames_is_not_tracked_but_reported(scene, tmp_path):
    path, people, _, keypoints = scene
    cameras = default_cameras(4, size=(320, 240))
    late = _only(keypoints, lambda t, c, m: t >= FRAMES - 2 or
                 _owner(keypoints, people, cameras, t, c, m) != 1)
    report = run_sequence(path, CONFIG, tmp_path / "out",
                          keypoints=save_keypoints(tmp_path / "late.npz", late), people="all",
                          figures=False, progress=False)
    assert len(report["people"]) == 1
    assert any(f"from frame {FRAMES - 2} on" in note for note in report["notes"])


def test_an_imports_keypoints_of_everybody_are_taken_and_blazeposes_one_person_not(scene,
                                                                                  tmp_path):
    import shutil

    from eetrack.io.keypoints import KEYPOINTS_FILE
    from eetrack.io.sequence import SequenceFolder
    from eetrack.pipeline.people import people_keypoints

    path, _, _, keypoints = scene
    copy = shutil.copytree(path, tmp_path / "seq")
    save_keypoints(copy / KEYPOINTS_FILE, keypoints)  # as `eetrack import pose2sim` writes JSON
    with SequenceFolder.open(copy) as seq:
        np.testing.assert_array_equal(people_keypoints(seq, None, False).xy, keypoints.xy)
    one = Keypoints2D(keypoints.xy[:, :, :1], keypoints.confidence[:, :, :1], keypoints.layout,
                      keypoints.names, keypoints.camera_names, "mediapipe")
    save_keypoints(copy / KEYPOINTS_FILE, one)
    with SequenceFolder.open(copy) as seq, pytest.MonkeyPatch.context() as patch:
        patch.setattr("eetrack.pipeline.people.detect_people",
                      lambda sequence, progress, frames: keypoints)  # the region detector runs
        np.testing.assert_array_equal(people_keypoints(seq, None, False).xy, keypoints.xy)
    saved = np.load(copy / "keypoints2d_people.npz")  # for the next run
    np.testing.assert_array_equal(saved["xy"], keypoints.xy)


def test_the_people_of_a_shorter_run_are_reported_over_its_frames(scene, tmp_path):
    """With --frames 0:8 each person's first and last frames and detected frames are those of
    the frames tracked, not of every frame the association saw."""
    path, _, keypoints, _ = scene
    report = run_sequence(path, CONFIG, tmp_path / "out", keypoints=keypoints, people="all",
                          frames=lambda n: range(0, 8), figures=False, progress=False)
    assert report["frames"] == list(range(8)) and report["people"]
    for person in report["people"]:
        assert 0 <= person["first_frame"] <= person["last_frame"] <= 7
        assert person["detected_frames"] <= 8
    assert report["sequence"] == str(path.absolute())


def test_the_people_detector_runs_on_the_frames_asked_for_and_keeps_them(scene, tmp_path):
    import shutil

    from eetrack.io.keypoints import detected_frames
    from eetrack.io.sequence import SequenceFolder
    from eetrack.pipeline.people import people_keypoints

    path, _, _, keypoints = scene
    copy = shutil.copytree(path, tmp_path / "seq")
    asked = []

    def detector(sequence, progress, frames):  # the built-in detector, of those frames only
        asked.append(frames)
        outside = np.ones(keypoints.n_frames, dtype=bool)
        outside[frames.start:frames.stop] = False
        xy = np.where(outside[:, None, None, None, None], np.nan, keypoints.xy)
        confidence = np.where(outside[:, None, None, None], 0.0, keypoints.confidence)
        return Keypoints2D(xy, confidence, keypoints.layout, keypoints.names,
                           keypoints.camera_names, "mediapipe-regions")

    saved = copy / "keypoints2d_people.npz"
    with SequenceFolder.open(copy) as seq, pytest.MonkeyPatch.context() as patch:
        patch.setattr("eetrack.pipeline.people.detect_people", detector)
        first = people_keypoints(seq, None, False, range(2, 6))
        assert asked == [range(2, 6)]
        assert detected_frames(saved).tolist() == [2 <= t < 6 for t in range(FRAMES)]
        np.testing.assert_array_equal(first.xy[2:6], keypoints.xy[2:6])
        people_keypoints(seq, None, False, range(3, 5))  # covered: read back, not detected
        assert asked == [range(2, 6)]
        later = people_keypoints(seq, None, False, range(8, 10))  # both runs' frames, one pass
        assert asked == [range(2, 6), range(2, 10)]
        assert detected_frames(saved).tolist() == [2 <= t < 10 for t in range(FRAMES)]
        np.testing.assert_array_equal(later.xy[2:10], keypoints.xy[2:10])
        people_keypoints(seq, None, False)  # every frame
        assert asked[-1] == range(FRAMES) and detected_frames(saved).all()
