"""Checkpoints: an interrupted run resumed gives bitwise the joints of an uninterrupted one."""

import numpy as np
import pytest

from eetrack.inference import tracker
from eetrack.inference.checkpoint import Checkpoint, CheckpointError, run_fingerprint
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.configfile import to_dict
from eetrack.io.sequence import SequenceFolder


@pytest.mark.parametrize("method", ["apf", "ee"])
def test_resumed_run_equals_an_uninterrupted_one(small_sequence, tmp_path, monkeypatch, method):
    config = TrackConfig(method=method, particles=80, layers=3, seed=2)
    frames = range(0, 11)
    with SequenceFolder.open(small_sequence) as seq:
        whole = track(seq, config, frames)
        fingerprint = run_fingerprint(to_dict(config), seq.path, frames)
        saving = Checkpoint(tmp_path / "run.checkpoint", fingerprint, every=3)
        real = tracker.ImageObservation.for_frame
        calls = []

        def interrupted(*args, **kwargs):
            calls.append(1)
            if len(calls) == 8:  # Ctrl-C while tracking frame 8
                raise KeyboardInterrupt
            return real(*args, **kwargs)

        monkeypatch.setattr(tracker.ImageObservation, "for_frame", interrupted)
        with pytest.raises(KeyboardInterrupt):
            track(seq, config, frames, checkpoint=saving)
        monkeypatch.setattr(tracker.ImageObservation, "for_frame", real)
        assert saving.path.is_file()  # saved after 6 frames
        resumed = track(seq, config, frames, checkpoint=Checkpoint(saving.path, fingerprint,
                                                                   every=3, resume=True))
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
