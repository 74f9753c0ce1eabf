"""`eetrack sync` and `eetrack track --offsets` on a rendered walk whose cameras are out of step."""

import json
import shutil

import numpy as np
import pytest

from eetrack.calibration.offsets import read_offsets
from eetrack.cli import main
from eetrack.io.keypoints import KEYPOINTS_FILE, save_keypoints
from eetrack.io.sequence import SequenceFolder
from eetrack.synthetic.sequences import default_cameras, shifted_walk, synthesize_from_joints
from tests.simulated_keypoints import unsynchronised_keypoints

TRUTH = [0.0, 2.0, -1.5]
N_FRAMES = 40
QUICK = "particles = 60\nlayers = 2\n[chamfer]\nedge_points = 30\n"


@pytest.fixture(scope="module")
def shifted(tmp_path_factory):
    """A 40-frame walk rendered into 3 cameras (320x240) that started out of step."""
    cameras = default_cameras(3, size=(320, 240))
    reference, seen, stature = shifted_walk(N_FRAMES, TRUTH, seed=4, oversample=2)
    path = synthesize_from_joints(tmp_path_factory.mktemp("shifted") / "walk", reference, 60.0,
                                  cameras, seed=4, stature_m=stature, camera_joints=seen)
    save_keypoints(path / KEYPOINTS_FILE,
                   unsynchronised_keypoints(cameras, seen, np.random.default_rng(4)))
    return path


def test_sync_writes_the_offsets(shifted, tmp_path, capsys):
    out = tmp_path / "offsets.toml"
    # 40 frames at 60 fps: shorter than the recordings whose offsets were measured accurate
    with pytest.warns(UserWarning, match=r"two cameras or more for 0\.7 s only.*at least 4 s"):
        assert main(["sync", str(shifted), "--out", str(out), "--max-offset", "6"]) == 0
    printed = capsys.readouterr().out
    assert "C2: offset +" in printed and "frames (+-" in printed
    offsets = read_offsets(out)
    assert np.abs(np.array(list(offsets.values())) - TRUTH).max() < 0.5, offsets
    assert main(["sync", str(shifted), "--out", str(out)]) == 2  # exists: not replaced
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert main(["sync", str(shifted), "--out", str(shifted / "calibration.toml")]) == 2
    assert "does not write over" in capsys.readouterr().err


def test_track_with_offsets(shifted, tmp_path, capsys):
    """The frames tracked are those every camera sees, counted in the first camera's frames."""
    config = tmp_path / "quick.toml"
    config.write_text(QUICK)
    offsets = tmp_path / "offsets.toml"
    offsets.write_text("[offsets]\n" + "".join(f"C{c + 1} = {o}\n" for c, o in enumerate(TRUTH)))
    runs = {}
    for name, extra in (("synced", ["--offsets", str(offsets)]), ("unsynced", [])):
        out = tmp_path / name
        args = ["track", str(shifted), "--out", str(out), "--config", str(config), "--seed",
                "1", "--no-figures", "--frames", "0:30", *extra]
        with pytest.warns(UserWarning, match="tracking frames 2:30") if extra else _nothing():
            assert main(args) == 0, capsys.readouterr().err
        runs[name] = json.loads((out / "report.json").read_text())
    synced = runs["synced"]
    assert synced["frames"] == list(range(2, 30))
    assert synced["time_offsets"] == {"offsets": dict(zip(["C1", "C2", "C3"], TRUTH,
                                                          strict=True)),
                                      "frames_every_camera_sees": [2, N_FRAMES - 2]}
    with np.load(tmp_path / "synced" / "joints.npz") as data:
        assert data["frames"].tolist() == list(range(2, 30))
    # out of step, the keypoints of one instant disagree: the refined joints are worse
    assert synced["mean_error_mm"] < runs["unsynced"]["mean_error_mm"]


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_track_with_offsets_detects_on_the_cameras_own_frames(shifted, tmp_path, capsys):
    """Without keypoints, the detector runs on each camera's own frames and saves them so."""
    pytest.importorskip("mediapipe.python.solutions.pose")
    raw = shutil.copytree(shifted, tmp_path / "raw")
    (raw / KEYPOINTS_FILE).unlink()
    config = tmp_path / "quick.toml"
    config.write_text(QUICK)
    offsets = tmp_path / "offsets.toml"
    offsets.write_text("[offsets]\n" + "".join(f"C{c + 1} = {o}\n" for c, o in enumerate(TRUTH)))
    args = ["track", str(raw), "--out", str(tmp_path / "out"), "--config", str(config),
            "--init", "auto", "--no-figures", "--frames", "0:8", "--offsets", str(offsets)]
    with pytest.warns(UserWarning, match="tracking frames 2:8"):
        assert main(args) == 0, capsys.readouterr().err
    with SequenceFolder.open(raw) as own:  # saved in the cameras' own frames: as detect does
        assert own.keypoints.n_frames == N_FRAMES and own.person_masks is not None
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["start"]["mode"] == "auto" and report["frames"][0] == 2
