"""One way to run a sequence: `eetrack track`, `eetrack batch` and run_sequence on raw video.

A raw sequence has images and a calibration only (no ground truth, no keypoints): the run detects
keypoints and person masks with the default set-up's BlazePose, starts from them and tracks. The
tests that detect need MediaPipe (the set-up installs it) and are skipped without it.
"""

import dataclasses
import functools
import json
import shutil
import warnings

import cv2
import numpy as np
import pytest
from distributed import LocalCluster

from eetrack.cli import main
from eetrack.inference import tracker
from eetrack.inference.checkpoint import checkpoint_beside
from eetrack.inference.tracker import TrackConfig, _model_masks
from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.keypoints import (
    KEYPOINTS_FILE,
    KeypointError,
    Keypoints2D,
    detected_frames,
    load_keypoints,
    save_keypoints,
)
from eetrack.io.person_masks import MASKS_FILE, MaskError, PersonMasks, mask_size_for, save_masks
from eetrack.io.safe_write import WriteError
from eetrack.io.sequence import SequenceError, SequenceFolder, body_shape_for
from eetrack.observation.keypoints.detectors import detect_and_save
from eetrack.pipeline import run
from eetrack.pipeline.run import run_sequence
from tests.simulated_keypoints import simulated_keypoints

QUICK = "particles = 60\nlayers = 2\n[chamfer]\nedge_points = 30\n"
RUN = ["--frames", "0:5", "--seed", "3", "--no-figures"]


def joints(folder):
    with np.load(folder / "joints.npz") as data:
        return data["joints"]


def raw_copy(sequence, folder):
    """A copy of a rendered sequence without its ground truth: images and a calibration."""
    copy = shutil.copytree(sequence, folder)
    (copy / "groundtruth.npz").unlink()
    return copy


def blank_camera(sequence, camera):
    """Paint every image of one camera a uniform grey (nobody in view)."""
    for image in sorted((sequence / "images" / camera).iterdir()):
        cv2.imwrite(str(image), np.full_like(cv2.imread(str(image)), 128))


@pytest.fixture
def mediapipe():
    return pytest.importorskip("mediapipe.python.solutions.pose")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    path = tmp_path_factory.mktemp("config") / "quick.toml"
    path.write_text(QUICK)
    return path


@pytest.fixture(scope="module")
def scheduler():
    """A scheduler with one worker in this process (so that a monkeypatch reaches the trials)."""
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                      host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster.scheduler_address


# ----------------------------------------------------------------------- track and batch alike
def test_batch_of_raw_sequences_detects_and_gives_the_joints_of_track(
        mediapipe, small_sequence, quick, tmp_path, capsys):
    singles, batched = {}, []
    for name in ("raw_a", "raw_b"):
        seq = raw_copy(small_sequence, tmp_path / "single" / name)
        if name == "raw_b":  # a second, different sequence: its first camera mirrored
            for image in sorted((seq / "images").iterdir())[0].iterdir():
                cv2.imwrite(str(image), cv2.imread(str(image))[:, ::-1])
        assert main(["track", str(seq), "--out", str(tmp_path / "track" / name),
                     "--config", str(quick), *RUN]) == 0
        assert (seq / KEYPOINTS_FILE).is_file() and (seq / MASKS_FILE).is_file()
        singles[name] = joints(tmp_path / "track" / name)
        batched.append(shutil.copytree(seq, tmp_path / "batch_input" / name,
                                       ignore=shutil.ignore_patterns(KEYPOINTS_FILE, MASKS_FILE)))
    assert not np.array_equal(singles["raw_a"], singles["raw_b"])
    out = tmp_path / "batch"
    assert main(["batch", *map(str, batched), "--out", str(out), "--workers", "2",
                 "--configs", str(quick), *RUN]) == 0
    for seq in batched:  # the batch detected, as track did, and tracked the same
        assert (seq / KEYPOINTS_FILE).is_file() and (seq / MASKS_FILE).is_file()
        assert np.array_equal(joints(out / f"{seq.name}__quick"), singles[seq.name])
        report = json.loads((out / f"{seq.name}__quick" / "report.json").read_text())
        assert report["start"]["mode"] == "auto" and report["status"] == "complete"
    assert "2 complete" in (out / "batch.md").read_text()
    capsys.readouterr()


def test_frames_limit_the_detection_and_a_later_run_detects_only_what_it_adds(
        mediapipe, small_sequence, quick, tmp_path, capsys, monkeypatch):
    # a run of a few frames of a long recording must not wait for the whole recording's
    # detection; what it detected is kept, and marked as what it is
    monkeypatch.setattr("eetrack.observation.keypoints.detectors.DETECTION_BLOCK", 4)
    seq = raw_copy(small_sequence, tmp_path / "raw")
    args = ["--config", str(quick), "--seed", "3", "--no-figures"]
    assert main(["track", str(seq), "--out", str(tmp_path / "a"), "--frames", "2:6", *args]) == 0
    assert "of frames 0:8 saved" in capsys.readouterr().err  # the blocks 0:4 and 4:8
    covered = detected_frames(seq / KEYPOINTS_FILE)
    assert covered.tolist() == [t < 8 for t in range(24)]
    first = load_keypoints(seq / KEYPOINTS_FILE)
    assert (first.confidence[~covered] == 0).all() and (first.confidence[covered] > 0).any()
    with SequenceFolder.open(seq) as opened:
        assert not opened.person_masks.present[~covered].any()
    assert json.loads((tmp_path / "a" / "report.json").read_text())["status"] == "complete"

    assert main(["track", str(seq), "--out", str(tmp_path / "b"), "--frames", "6:9", *args]) == 0
    assert "of frames 8:12 saved" in capsys.readouterr().err  # 4:8 was there
    again = load_keypoints(seq / KEYPOINTS_FILE)
    assert detected_frames(seq / KEYPOINTS_FILE).tolist() == [t < 12 for t in range(24)]
    np.testing.assert_array_equal(again.xy[:8], first.xy[:8])  # kept, not detected again

    assert main(["track", str(seq), "--out", str(tmp_path / "c"), "--frames", "3:10", *args]) == 0
    assert "saved" not in capsys.readouterr().err  # every frame was there
    np.testing.assert_array_equal(load_keypoints(seq / KEYPOINTS_FILE).xy, again.xy, strict=True)

    # the same keypoints, to the bit, as one detection of those frames: a frame's keypoints do
    # not depend on which runs detected it
    once = raw_copy(small_sequence, tmp_path / "once")
    with SequenceFolder.open(once) as opened:
        detect_and_save(opened, progress=False, frames=range(0, 12))
    np.testing.assert_array_equal(load_keypoints(once / KEYPOINTS_FILE).xy[:12], again.xy[:12])

    with SequenceFolder.open(seq) as opened:  # a command of every frame completes the file
        whole = run.sequence_keypoints(opened, progress=False)
    assert detected_frames(seq / KEYPOINTS_FILE).all() and whole.n_frames == 24
    assert (whole.confidence.max(axis=(1, 2, 3)) > 0).mean() > 0.9
    np.testing.assert_array_equal(whole.xy[:12], again.xy[:12])


def test_detect_completes_a_partial_detection_instead_of_refusing_it(
        mediapipe, small_sequence, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("eetrack.observation.keypoints.detectors.DETECTION_BLOCK", 8)
    seq = raw_copy(small_sequence, tmp_path / "raw")
    with SequenceFolder.open(seq) as opened:
        detect_and_save(opened, progress=False, frames=range(0, 5))
    first = load_keypoints(seq / KEYPOINTS_FILE)
    assert main(["detect", str(seq)]) == 0
    assert "the frames it lacked detected" in capsys.readouterr().out
    assert detected_frames(seq / KEYPOINTS_FILE).all()
    np.testing.assert_array_equal(load_keypoints(seq / KEYPOINTS_FILE).xy[:8], first.xy[:8])
    assert main(["detect", str(seq)]) == 2  # complete: replaced only with --overwrite
    assert "pass --overwrite" in capsys.readouterr().err


def test_the_masks_written_beside_given_keypoints_serve_the_run(small_sequence, tmp_path):
    # eetrack detect SEQ --out DIR/kp.npz writes DIR/masks.npz: a run given --keypoints
    # DIR/kp.npz used no masks (no mask foreground, and no word of it)
    seq = raw_copy(small_sequence, tmp_path / "seq")
    with SequenceFolder.open(seq) as opened:
        names, sizes = opened.camera_names, [cam.size for cam in opened.cameras]
        w, h = mask_size_for(sizes[0])
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 200, (24, len(names), 1, 33, 2))
    folder = tmp_path / "detected"
    folder.mkdir()
    given = save_keypoints(folder / "kp.npz", Keypoints2D(
        xy, np.full(xy.shape[:-1], 0.9), "blazepose_33", LAYOUTS["blazepose_33"], names,
        "mediapipe"))
    beside = PersonMasks.from_masks(rng.random((24, len(names), h, w)) < 0.5,
                                    np.ones((24, len(names)), bool), sizes, names)
    save_masks(folder / MASKS_FILE, beside)
    with SequenceFolder.open(seq) as opened:
        assert opened.person_masks is None
        run.given_keypoints(given, opened)
        np.testing.assert_array_equal(opened.person_masks.bits, beside.bits)
    save_masks(folder / MASKS_FILE, PersonMasks(beside.bits[:5], beside.present[:5],
                                                beside.mask_size, beside.image_sizes,
                                                beside.camera_names))  # of 5 frames
    with SequenceFolder.open(seq) as opened, pytest.warns(UserWarning, match="not used"):
        run.given_keypoints(given, opened)
        assert opened.person_masks is None


def test_keypoints_of_other_frames_given_to_a_command_are_refused(small_sequence, tmp_path,
                                                                   capsys):
    # a track --frames run's keypoints2d.npz holds nothing outside its frames: given with
    # --keypoints to a run of other frames, it would pass for frames where nobody was seen
    with SequenceFolder.open(small_sequence) as seq:
        names = seq.camera_names
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 200, (24, len(names), 1, 33, 2))
    detected = np.arange(24) >= 12
    xy[~detected] = np.nan
    partial = tmp_path / "kp.npz"
    save_keypoints(partial, Keypoints2D(xy, np.where(np.isfinite(xy[..., 0]), 0.9, 0.0),
                                        "blazepose_33", LAYOUTS["blazepose_33"], names,
                                        "mediapipe"), detected)
    assert main(["track", str(small_sequence), "--out", str(tmp_path / "out"), "--keypoints",
                 str(partial), "--frames", "0:5"]) == 2
    err = capsys.readouterr().err
    assert "a detection of 12 of its 24 frames only" in err and "frames 0:5 are needed" in err
    assert not (tmp_path / "out").exists()
    assert main(["sync", str(small_sequence), "--out", str(tmp_path / "o.toml"), "--keypoints",
                 str(partial)]) == 2
    assert "frames 0:24 are needed" in capsys.readouterr().err


def test_the_frames_a_run_reads_with_time_offsets_are_the_cameras_own(small_sequence):
    with SequenceFolder.open(small_sequence) as seq:
        assert run.frames_read(seq, range(3, 7)) == range(3, 7)
        names = seq.camera_names
    offsets = {names[0]: 0.0, names[1]: 1.5, names[2]: -2.0}
    with SequenceFolder.open(small_sequence, offsets) as seq:
        # camera c's frame t is its own t - o_c, between the two frames around it
        assert run.frames_read(seq, range(3, 7)) == range(1, 9)
        assert run.frames_read(seq, range(0, 24)) == range(0, 24)  # within the recording


def test_an_interrupted_batch_trial_resumes_from_its_checkpoint(
        small_sequence, scheduler, tmp_path, monkeypatch):
    config = TrackConfig(particles=60, layers=2, seed=3)
    def frames(n):
        return range(0, 9)

    whole = run_sequence(small_sequence, config, tmp_path / "whole", frames=frames,
                         figures=False, progress=False)
    assert whole["status"] == "complete"
    monkeypatch.setattr(run, "checkpoint_beside", functools.partial(checkpoint_beside, every=2))
    real, calls = tracker.ImageObservation.for_frame, []

    def counted(*args, **kwargs):
        calls.append(1)
        if stop and len(calls) == 6:  # Ctrl-C while tracking the 6th frame
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tracker.ImageObservation, "for_frame", counted)
    out = tmp_path / "batch"
    stop = True
    with pytest.raises(KeyboardInterrupt):  # as the batch's worker would have been
        run_sequence(small_sequence, config, out / "walk", frames=frames, figures=False,
                     progress=False)
    assert (out / ".walk.checkpoint").is_file() and not (out / "walk").exists()
    stop, calls[:] = False, []
    assert main(["batch", str(small_sequence), "--out", str(out), "--scheduler", scheduler,
                 "--particles", "60", "--layers", "2", "--frames", "0:9", "--seed", "3",
                 "--no-figures"]) == 0
    assert len(calls) == 4  # frames 5-8: resumed after the 4 frames saved, not from the start
    assert np.array_equal(joints(out / "walk"), joints(tmp_path / "whole"))
    assert not (out / ".walk.checkpoint").exists()


# ------------------------------------------------------------------------------ bad input
def test_a_pose2sim_project_given_as_a_sequence_says_how_to_import_it(tmp_path, capsys):
    """The command to copy, with the path quoted for the shell (a name with a space)."""
    project = tmp_path / "my project"
    for sub in ("calibration", "videos"):
        (project / sub).mkdir(parents=True)
    assert main(["track", str(project), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "a Pose2Sim project" in err
    assert f"eetrack import pose2sim '{project}' --out SEQ" in err
    assert not (tmp_path / "out").exists()


def test_a_video_where_nobody_is_detected_is_one_line_and_writes_nothing(
        mediapipe, small_sequence, tmp_path, capsys):
    seq = raw_copy(small_sequence, tmp_path / "empty")
    for camera in (seq / "images").iterdir():
        blank_camera(seq, camera.name)
    assert main(["track", str(seq), "--out", str(tmp_path / "out"), *RUN]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.split("\n") if "error:" in line]  # beside the progress bars
    assert len(lines) == 1 and "found nobody in any of the 24 frames" in lines[0]  # its block
    assert lines[0].startswith("eetrack track: error: ") and str(seq) in lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists() and not (seq / KEYPOINTS_FILE).exists()


def test_a_camera_that_never_sees_anybody_is_named_and_the_run_goes_on(
        mediapipe, small_sequence, quick, tmp_path):
    seq = raw_copy(small_sequence, tmp_path / "one_blind")
    with SequenceFolder.open(seq) as opened:
        blind = opened.camera_names[1]
    blank_camera(seq, blind)
    with pytest.warns(UserWarning, match="found nobody in camera") as warned:
        assert main(["track", str(seq), "--out", str(tmp_path / "out"), "--config",
                     str(quick), *RUN]) == 0
    named = [str(w.message) for w in warned if "found nobody" in str(w.message)]
    assert len(named) == 1 and f"camera {blind!r}" in named[0] and str(seq) in named[0]
    assert (tmp_path / "out" / "joints.npz").is_file()


@pytest.mark.parametrize("refusal", [
    PermissionError(13, "Permission denied"),  # the file system's
    WriteError("the folder is not writable"),  # eetrack's own check, before writing
])
def test_a_read_only_sequence_keeps_its_detections_for_the_run(
        mediapipe, small_sequence, quick, tmp_path, monkeypatch, refusal):
    seq = raw_copy(small_sequence, tmp_path / "read_only")

    def refuse(path, *args):
        raise refusal

    monkeypatch.setattr("eetrack.observation.keypoints.detectors.save_masks", refuse)
    config = TrackConfig(particles=60, layers=2, seed=3)
    config = dataclasses.replace(config, features=dataclasses.replace(config.features,
                                                                      foreground="mask"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report = run_sequence(seq, config, tmp_path / "out", frames=lambda n: range(4),
                              figures=False, progress=False)
    assert any("cannot be saved there" in str(w.message) for w in caught)
    assert report["foreground"] == "mask"  # the masks of memory served the run
    assert not (seq / MASKS_FILE).exists()


def test_masks_of_the_wrong_size_or_cameras_are_refused_by_the_sequence(small_sequence,
                                                                       tmp_path, capsys):
    seq = shutil.copytree(small_sequence, tmp_path / "seq")
    with SequenceFolder.open(seq) as opened:
        names, T = opened.camera_names, opened.n_frames
    ok = np.ones((T, len(names)), bool)
    wrong = PersonMasks.from_masks(np.zeros((T, len(names), 12, 16)), ok,
                                   [(640, 480)] * len(names), names)
    save_masks(seq / MASKS_FILE, wrong)
    with SequenceFolder.open(seq) as opened, pytest.raises(MaskError, match="640x480 images"):
        opened.person_masks  # noqa: B018
    (tmp_path / "mask.toml").write_text('[features]\nforeground = "mask"\n')
    assert main(["track", str(seq), "--out", str(tmp_path / "out"), "--config",
                 str(tmp_path / "mask.toml"), *RUN]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(seq / MASKS_FILE) in err
    save_masks(seq / MASKS_FILE, PersonMasks.from_masks(
        np.zeros((T, 2, 12, 16)), ok[:, :2], [(320, 240)] * 2, names[:2]))
    with SequenceFolder.open(seq) as opened, pytest.raises(MaskError, match="cameras"):
        opened.person_masks  # noqa: B018


def test_detected_masks_cover_the_rendered_person(mediapipe, small_sequence, tmp_path):
    seq = shutil.copytree(small_sequence, tmp_path / "seq")
    assert main(["detect", str(seq)]) == 0
    with SequenceFolder.open(seq) as opened:
        masks = opened.person_masks
        shape = body_shape_for(opened, opened.groundtruth.joints[0])
        ious = []
        for t in range(0, opened.n_frames, 4):
            truth = _model_masks(opened.groundtruth.joints[t][None], shape, opened.cameras)
            for c, cam in enumerate(opened.cameras):
                found = masks.mask(t, c, cam.size)
                if found is not None:
                    ious.append((found & truth[c]).sum() / (found | truth[c]).sum())
    # the cone model is not the rendered body's outline, so the overlap is not complete
    assert len(ious) >= 15 and np.median(ious) > 0.5, np.round(ious, 2)
    assert (seq / MASKS_FILE).stat().st_size < 200_000


def test_a_missing_sequence_is_still_one_line():
    with pytest.raises(SequenceError, match="no such directory"):
        SequenceFolder.open("/nonexistent/eetrack/sequence")


def test_an_output_inside_the_sequences_frames_is_refused(small_sequence, tmp_path, capsys):
    seq = shutil.copytree(small_sequence, tmp_path / "seq")
    camera = sorted((seq / "images").iterdir())[0]
    for out in (seq / "images" / "C9", camera / "run"):
        assert main(["track", str(seq), "--out", str(out), *RUN]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "inside the sequence's images/ folder" in err
        assert not out.exists()
    with SequenceFolder.open(seq) as opened:  # still a sequence of its cameras
        assert len(opened.cameras) == 3


def test_detect_keeps_existing_keypoints_without_overwrite(small_sequence, tmp_path, capsys):
    seq = shutil.copytree(small_sequence, tmp_path / "seq")
    imported = seq / KEYPOINTS_FILE
    imported.write_bytes(b"an import's keypoints")
    assert main(["detect", str(seq)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pass --overwrite" in err and str(imported) in err
    assert imported.read_bytes() == b"an import's keypoints"
    assert not (seq / MASKS_FILE).exists()


def test_an_output_finds_its_sequence_from_any_folder(small_sequence, quick, tmp_path,
                                                      monkeypatch):
    """A sequence given as a relative path is recorded absolute: an export run from another
    folder takes its frame rate from the sequence, not the default."""
    from eetrack.export.exports import load_output

    monkeypatch.chdir(small_sequence.parent)
    out = tmp_path / "out"
    assert main(["track", small_sequence.name, "--out", str(out), "--config", str(quick),
                 "--frames", "0:3", "--no-figures"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["sequence"] == str(small_sequence)
    assert (out / report["sequence_from_output"]).resolve() == small_sequence.resolve()
    with SequenceFolder.open(small_sequence) as seq:
        assert report["fps"] == seq.fps
    monkeypatch.chdir(tmp_path)
    tracked = load_output(out)
    assert tracked.sequence == small_sequence and "sequence.toml" in tracked.fps_source


@pytest.mark.parametrize("saved", [False, True])
def test_an_interrupted_run_says_whether_it_can_be_resumed(saved, small_sequence, tmp_path,
                                                           monkeypatch, capsys):
    def interrupted(sequence, config, frames, progress, keypoints, checkpoint):
        if saved:
            checkpoint.save({"frame": 3})
        raise KeyboardInterrupt

    monkeypatch.setattr(run, "track", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(small_sequence, TrackConfig(), tmp_path / "out", figures=False)
    err = capsys.readouterr().err
    assert ("--resume continues it" in err) == saved
    assert ("nothing to resume" in err) != saved


def test_json_keypoints_of_the_first_frames_serve_a_run_of_those_frames(
        small_sequence, tmp_path, monkeypatch):
    """A JSON folder ending before the sequence's last frame: the rest have no detection."""
    with SequenceFolder.open(small_sequence) as seq:
        full = simulated_keypoints(seq.cameras, seq.groundtruth.joints, np.random.default_rng(3))
        first = dataclasses.replace(full, xy=full.xy[:12], confidence=full.confidence[:12])
        monkeypatch.setattr(run, "read_openpose_folder", lambda path, names: first)
        (tmp_path / "json").mkdir()
        with pytest.warns(UserWarning, match="frames 12-23 have no keypoints"):
            given = run.given_keypoints(tmp_path / "json", seq)
    assert given.n_frames == 24
    np.testing.assert_array_equal(given.xy[:12], full.xy[:12])
    assert np.isnan(given.xy[12:]).all() and not given.confidence[12:].any()
    with SequenceFolder.open(small_sequence) as seq:  # more frames than the sequence: refused
        more = dataclasses.replace(full, xy=np.concatenate([full.xy, full.xy[:2]]),
                                   confidence=np.concatenate([full.confidence,
                                                              full.confidence[:2]]))
        monkeypatch.setattr(run, "read_openpose_folder", lambda path, names: more)
        with pytest.raises(KeypointError, match="26 frames, but the sequence has 24"):
            run.given_keypoints(tmp_path / "json", seq)


@pytest.mark.parametrize("resume", [False, True])
def test_a_run_without_resume_says_it_replaces_an_interrupted_runs_checkpoint(resume, tmp_path,
                                                                             capsys):
    from types import SimpleNamespace

    saving = SimpleNamespace(resume=resume, path=tmp_path / ".out.checkpoint",
                             load=lambda: None)
    run._say_resume(saving, progress=True)
    assert capsys.readouterr().err.startswith("--resume: no checkpoint") == resume
    saving.path.write_bytes(b"a checkpoint")
    run._say_resume(saving, progress=True)
    err = capsys.readouterr().err
    assert ("replaces it" in err and "--resume" in err) != resume
    assert ("resuming the interrupted run" in err) == resume
