"""Checkpoints: an interrupted run resumed gives bitwise the joints of an uninterrupted one."""

import os

import numpy as np
import pytest

from eetrack.config.configfile import to_dict
from eetrack.inference import tracker
from eetrack.inference.checkpoint import Checkpoint, CheckpointError, run_fingerprint
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.keypoints import KEYPOINTS_FILE, Keypoints2D, save_keypoints
from eetrack.io.sequence import SequenceFolder


def _whole_and_resumed(seq, config, frames, tmp_path, monkeypatch, every, interrupt_at,
                       **track_args):
    """An uninterrupted run, and the same run stopped by Ctrl-C at ``interrupt_at`` image
    evaluations with a checkpoint every ``every`` frames, then resumed from it."""
    whole = track(seq, config, frames, **track_args)
    fingerprint = run_fingerprint(to_dict(config), seq.path, frames)
    saving = Checkpoint(tmp_path / "run.checkpoint", fingerprint, every=every)
    real = tracker.ImageObservation.for_frame
    calls = []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == interrupt_at:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tracker.ImageObservation, "for_frame", interrupted)
    with pytest.raises(KeyboardInterrupt):
        track(seq, config, frames, checkpoint=saving, **track_args)
    monkeypatch.setattr(tracker.ImageObservation, "for_frame", real)
    assert saving.path.is_file()  # saved before the interruption
    resumed = track(seq, config, frames, checkpoint=Checkpoint(saving.path, fingerprint,
                                                               every=every, resume=True),
                    **track_args)
    return whole, resumed


@pytest.mark.parametrize("method", ["apf", "ee"])
def test_resumed_run_equals_an_uninterrupted_one(small_sequence, tmp_path, monkeypatch, method):
    config = TrackConfig(method=method, particles=80, layers=3, seed=2)
    with SequenceFolder.open(small_sequence) as seq:  # Ctrl-C while tracking frame 8
        whole, resumed = _whole_and_resumed(seq, config, range(0, 11), tmp_path, monkeypatch,
                                            every=3, interrupt_at=8)
    assert np.array_equal(resumed.joints, whole.joints)
    assert np.array_equal(resumed.poses, whole.poses)
    if method == "ee":
        assert np.array_equal(resumed.limbs, whole.limbs)


def test_a_checkpoint_of_another_run_is_refused(tmp_path):
    path = tmp_path / "run.checkpoint"
    Checkpoint(path, "a").save({"x": 1})
    assert Checkpoint(path, "a", resume=True).load() == {"x": 1}
    assert Checkpoint(path, "a").load() is None  # not resuming: start afresh
    with pytest.raises(CheckpointError, match="another run"):
        Checkpoint(path, "b", resume=True).load()
    path.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="unreadable"):
        Checkpoint(path, "a", resume=True).load()
    a = run_fingerprint({"seed": 1}, tmp_path, range(3))
    assert a != run_fingerprint({"seed": 2}, tmp_path, range(3))
    assert a != run_fingerprint({"seed": 1}, tmp_path, range(4))


# ------------------------------------------------------------------ safety and fingerprints
class _Planted:
    """A pickle that creates a file when it is loaded (what a hostile checkpoint would do)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_planted_pickle_is_not_loaded(tmp_path):
    import pickle

    path, ran = tmp_path / "run.checkpoint", tmp_path / "ran"
    path.write_bytes(pickle.dumps({"fingerprint": "a", "state": _Planted(ran)}))
    with pytest.raises(CheckpointError, match="unreadable checkpoint"):
        Checkpoint(path, "a", resume=True).load()
    assert not ran.exists()


def test_a_pickle_inside_an_npz_is_not_loaded(tmp_path):
    path, ran = tmp_path / "run.checkpoint", tmp_path / "ran"
    with open(path, "wb") as f:
        np.savez(f, state=np.array([_Planted(ran)], dtype=object))
    with pytest.raises(CheckpointError, match="pickled Python objects"):
        Checkpoint(path, "a", resume=True).load()
    assert not ran.exists()


def test_resume_of_a_planted_pickle_exits_2_and_runs_nothing(small_sequence, tmp_path, capsys):
    import pickle

    from eetrack.cli import main

    ran = tmp_path / "ran"
    (tmp_path / ".out.checkpoint").write_bytes(pickle.dumps(_Planted(ran)))
    code = main(["track", str(small_sequence), "--out", str(tmp_path / "out"), "--frames", "0:3",
                 "--particles", "50", "--layers", "2", "--no-figures", "--resume"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2 and len(err) == 1 and ".out.checkpoint" in err[0]
    assert not ran.exists() and not (tmp_path / "out").exists()


def test_state_types_survive_a_checkpoint(tmp_path):
    rng = np.random.default_rng(4)
    rng.normal(size=3)
    state = {"particles": np.arange(6.0).reshape(2, 3), "poses": [np.ones(2), np.zeros(2)],
             "seconds": [0.1, 1 / 3], "health": [np.float64(np.nan), np.float64(2.5)],
             "recovered": [3, 7], "evaluations": [np.int64(5)], "rng": rng.bit_generator.state,
             "limbs": None, "pair": (1, "a"), "counts": {"arms": 2}}
    path = tmp_path / "run.checkpoint"
    Checkpoint(path, {"configuration": "x"}).save(state)
    back = Checkpoint(path, {"configuration": "x"}, resume=True).load()
    assert back["rng"] == rng.bit_generator.state
    assert back["pair"] == (1, "a") and back["counts"] == {"arms": 2} and back["limbs"] is None
    assert type(back["health"][1]) is np.float64 and np.isnan(back["health"][0])
    assert type(back["evaluations"][0]) is np.int64 and back["recovered"] == [3, 7]
    assert back["seconds"] == [0.1, 1 / 3]
    assert np.array_equal(back["particles"], state["particles"])
    restored = np.random.default_rng()
    restored.bit_generator.state = back["rng"]
    assert np.array_equal(restored.normal(size=4), rng.normal(size=4))


def _fingerprint(seq, keypoints=None, config=None, frames=range(0, 5)):
    return run_fingerprint(config or {"seed": 1}, seq, frames, keypoints)


@pytest.mark.parametrize("change, named", [
    (lambda s: (s / "calibration.toml").write_text((s / "calibration.toml").read_text() + "\n"),
     "the calibration"),
    (lambda s: (s / "sequence.toml").write_text((s / "sequence.toml").read_text() + "\n"),
     "sequence.toml"),
    (lambda s: (s / "groundtruth.npz").write_bytes((s / "groundtruth.npz").read_bytes() + b"\0"),
     "the ground truth"),
    (lambda s: next((s / "images").rglob("*.png")).write_bytes(b"another walk"),
     "the images or videos"),
])
def test_resume_refusal_says_what_differs_in_the_sequence(small_sequence, tmp_path, change,
                                                          named):
    import shutil

    seq = tmp_path / "seq"
    shutil.copytree(small_sequence, seq)
    path = tmp_path / "run.checkpoint"
    Checkpoint(path, _fingerprint(seq)).save({"x": 1})
    change(seq)  # the same path, other content (a folder replaced by another walk)
    with pytest.raises(CheckpointError, match="another run") as err:
        Checkpoint(path, _fingerprint(seq), resume=True).load()
    assert named in str(err.value)


def test_resume_refusal_says_the_keypoints_differ(small_sequence, tmp_path):
    kp = tmp_path / "kp.npz"
    kp.write_bytes(b"first detections")
    path = tmp_path / "run.checkpoint"
    Checkpoint(path, _fingerprint(small_sequence, kp)).save({"x": 1})
    kp.write_bytes(b"other detections")
    with pytest.raises(CheckpointError, match="--keypoints differs"):
        Checkpoint(path, _fingerprint(small_sequence, kp), resume=True).load()
    with pytest.raises(CheckpointError, match="--keypoints differs"):
        Checkpoint(path, _fingerprint(small_sequence), resume=True).load()


def test_resume_refusal_names_the_configuration_and_frames(small_sequence, tmp_path):
    path = tmp_path / "run.checkpoint"
    Checkpoint(path, _fingerprint(small_sequence)).save({"x": 1})
    with pytest.raises(CheckpointError, match="the configuration differs"):
        Checkpoint(path, _fingerprint(small_sequence, config={"seed": 2}), resume=True).load()
    with pytest.raises(CheckpointError, match="the frames differ") as err:
        Checkpoint(path, _fingerprint(small_sequence, frames=range(0, 6)), resume=True).load()
    assert "configuration" not in str(err.value)


def test_the_same_inputs_give_the_same_fingerprint_elsewhere(small_sequence, tmp_path):
    import shutil

    moved = tmp_path / "moved"
    shutil.copytree(small_sequence, moved)
    same = _fingerprint(small_sequence)
    other = _fingerprint(moved)
    assert {k: v for k, v in same.items() if k != "frame_files"} == {
        k: v for k, v in other.items() if k != "frame_files"}  # content, not the path


def test_a_linked_checkpoint_is_neither_read_nor_written_through(small_sequence, tmp_path):
    from eetrack.inference.checkpoint import checkpoint_beside

    victim = tmp_path / "victim"
    victim.write_bytes(b"keep")
    (tmp_path / ".out.checkpoint").symlink_to(victim)
    for resume in (False, True):
        with pytest.raises(CheckpointError, match="symbolic link"):
            checkpoint_beside(tmp_path / "out", {}, small_sequence, range(3), resume)
    with pytest.raises(ValueError, match="symbolic link"):
        Checkpoint(tmp_path / ".out.checkpoint", "a").save({"x": 1})
    with pytest.raises(CheckpointError, match="symbolic link"):
        Checkpoint(tmp_path / ".out.checkpoint", "a", resume=True).load()
    assert victim.read_bytes() == b"keep"


def test_a_checkpoint_that_cannot_be_written_is_refused_before_tracking(small_sequence,
                                                                        tmp_path):
    from eetrack.inference.checkpoint import checkpoint_beside

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        with pytest.raises(CheckpointError, match="not writable"):
            checkpoint_beside(locked / "out", {}, small_sequence, range(3))
    finally:
        locked.chmod(0o700)


def test_a_checkpoint_name_too_long_is_refused_before_tracking(small_sequence, tmp_path):
    from eetrack.inference.checkpoint import checkpoint_beside

    with pytest.raises(CheckpointError, match="too long"):
        checkpoint_beside(tmp_path / ("o" * 235), {}, small_sequence, range(3))


def test_a_checkpoint_with_a_crafted_header_is_one_line(tmp_path):
    import io
    import zipfile

    buf = io.BytesIO()
    header = np.lib.format.header_data_from_array_1_0(np.zeros(3))
    header["shape"] = (2**42,)
    np.lib.format.write_array_header_1_0(buf, header)
    path = tmp_path / "run.checkpoint"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("state.npy", buf.getvalue())
    with pytest.raises(CheckpointError, match="declares shape") as err:
        Checkpoint(path, "a", resume=True).load()
    assert "\n" not in str(err.value)


def test_a_run_that_starts_late_resumes_bitwise(small_sequence, tmp_path, monkeypatch):
    """Frames 0-2 without keypoints: forward from frame 3, interrupted, resumed, then back."""
    from tests.simulated_keypoints import blackout, simulated_keypoints

    config = TrackConfig(method="apf", particles=80, layers=3, seed=2, init="auto")
    with SequenceFolder.open(small_sequence) as seq:
        keypoints = blackout(simulated_keypoints(seq.cameras, seq.groundtruth.joints,
                                                  np.random.default_rng(0), head=False), range(3))
        whole, resumed = _whole_and_resumed(seq, config, range(0, 11), tmp_path, monkeypatch,
                                            every=2, interrupt_at=10, keypoints=keypoints)
    assert whole.start["frame"] == 3 and len(whole.joints) == 11
    assert np.array_equal(resumed.joints, whole.joints)
    assert np.array_equal(resumed.poses, whole.poses)


def test_resume_says_whether_a_checkpoint_was_found(small_sequence, tmp_path, capsys):
    from eetrack.cli import main

    args = ["track", str(small_sequence), "--out", str(tmp_path / "out"), "--frames", "0:3",
            "--particles", "50", "--layers", "2", "--no-figures", "--resume"]
    assert main(args) == 0
    assert "--resume: no checkpoint of an interrupted run" in capsys.readouterr().err


def test_the_sequences_keypoints_count_over_the_frames_a_run_reads(tmp_path):
    # another run's detection of other frames into keypoints2d.npz must not make an
    # interrupted run's checkpoint unusable; a change of the run's own frames must
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 100, (10, 2, 1, 17, 2))
    xy[5:] = np.nan
    confidence = np.where(np.isfinite(xy[..., 0]), 0.9, 0.0)
    names = LAYOUTS["coco_17"]

    def save(xy, confidence, detected):
        save_keypoints(tmp_path / KEYPOINTS_FILE, Keypoints2D(
            xy, confidence, "coco_17", names, ("a", "b"), "mediapipe"), detected)
        return run_fingerprint({"seed": 1}, tmp_path, range(1, 4), keypoint_frames=range(0, 5))

    before = save(xy, confidence, np.arange(10) < 5)
    more = xy.copy()
    more[5:] = rng.uniform(0, 100, more[5:].shape)  # frames 5-9 detected by another run
    more_confidence = confidence.copy()
    more_confidence[5:] = 0.8
    assert save(more, more_confidence, None) == before
    changed = more.copy()
    changed[2, 0, 0, 3] += 1.0  # one of the run's own keypoints
    assert save(changed, more_confidence, None)["sequence_keypoints"] != (
        before["sequence_keypoints"])
    whole = run_fingerprint({"seed": 1}, tmp_path, range(1, 4))  # without frames: every byte
    assert whole["sequence_keypoints"] != before["sequence_keypoints"]


def test_resume_of_a_finished_run_says_there_is_nothing_to_resume(small_sequence, tmp_path,
                                                                   capsys):
    from eetrack.cli import main

    out = tmp_path / "out"
    args = ["track", str(small_sequence), "--out", str(out), "--frames", "0:3", "--particles",
            "50", "--layers", "2", "--no-figures"]
    assert main(args) == 0
    before = (out / "report.json").read_bytes()
    capsys.readouterr()
    assert main([*args, "--resume"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "holds a finished run" in err[0] and "nothing to resume" in err[0]
    assert (out / "report.json").read_bytes() == before  # untouched
    assert main([*args, "--resume", "--overwrite"]) == 0  # runs it again from the start
