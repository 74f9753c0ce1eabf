"""Calibration from the person's keypoints: extrinsics recovered from a walk seen by 4 cameras.

The simulated detector projects the true joints with pixel noise; the cameras recovered from the
keypoints must match the true ones after a similarity alignment, with the scale from the stature.
"""

import shutil

import numpy as np
import pytest

from eetrack.calibration import from_keypoints
from eetrack.calibration.from_keypoints import KeypointCalibrationError, calibrate_from_keypoints
from eetrack.cli import main
from eetrack.geometry.alignment import camera_errors, similarity_transform
from eetrack.geometry.body import J
from eetrack.io.calibration import read_calibration
from eetrack.io.keypoints import save_keypoints
from eetrack.io.sequence import SequenceFolder
from eetrack.synthetic.sequences import default_cameras, shifted_walk
from tests.simulated_keypoints import simulated_keypoints, unsynchronised_keypoints


def errors(estimated, true):
    """Centre (mm) and rotation (degrees) errors after the similarity alignment, its s and R."""
    found = camera_errors(estimated, true)
    s, R, _ = similarity_transform(np.array([c.centre for c in estimated]),
                                   np.array([c.centre for c in true]))
    return found["centre_mm"], found["rotation_deg"], s, R


@pytest.mark.parametrize("seed", [0, 3])
def test_cameras_from_a_walk(seed):
    cameras = default_cameras(4)
    _, seen, stature = shifted_walk(120, [0.0] * 4, seed=seed)
    keypoints = unsynchronised_keypoints(cameras, seen, np.random.default_rng(seed), 1.5)
    # the intrinsics only: the extrinsics given are wrong on purpose
    intrinsics = [type(c)(c.name, c.size, c.K, c.dist, np.eye(3), np.zeros(3)) for c in cameras]
    result = calibrate_from_keypoints(keypoints, intrinsics, stature)
    centre_mm, rotation_deg, scale, R = errors(result.cameras, cameras)
    assert centre_mm.max() < 30 and rotation_deg.max() < 1.0, (centre_mm, rotation_deg)
    assert abs(scale - 1) < 0.05  # metres from the stature
    assert np.degrees(np.arccos(R[2, 2])) < 5  # Z up
    assert max(result.rms_px.values()) < 3.0
    ankles = result.points[:, [J["l_ankle"], J["r_ankle"]], 2]  # above the floor z = 0
    assert abs(np.nanpercentile(ankles, 10) - 0.045 * stature) < 0.05
    np.testing.assert_allclose([c.K for c in result.cameras], [c.K for c in cameras])


def test_a_constant_keypoint_bias_of_every_view_is_taken_off(monkeypatch):
    """Keypoints 4 px off the joints, differently per view and joint (a detector's bias)."""
    cameras = default_cameras(4)
    _, seen, stature = shifted_walk(120, [0.0] * 4, seed=0)
    keypoints = unsynchronised_keypoints(cameras, seen, np.random.default_rng(0), 1.5)
    bias = np.random.default_rng(7).normal(0, 4.0, (1, *keypoints.xy.shape[1:]))
    biased = type(keypoints)(keypoints.xy + bias, keypoints.confidence, keypoints.layout,
                             keypoints.names, keypoints.camera_names, keypoints.detector)
    intrinsics = [type(c)(c.name, c.size, c.K, c.dist, np.eye(3), np.zeros(3)) for c in cameras]
    centre_mm, rotation_deg, _, _ = errors(
        calibrate_from_keypoints(biased, intrinsics, stature).cameras, cameras)
    assert centre_mm.max() < 60 and rotation_deg.max() < 1.5, (centre_mm, rotation_deg)
    monkeypatch.setattr(from_keypoints, "BIAS_ROUNDS", 0)  # the biases left in
    centre_mm, _, _, _ = errors(calibrate_from_keypoints(biased, intrinsics, stature).cameras,
                                cameras)
    assert centre_mm.max() > 80, centre_mm


def test_a_camera_that_sees_too_little_is_named():
    cameras = default_cameras(3)
    _, seen, stature = shifted_walk(60, [0.0] * 3, seed=1)
    keypoints = unsynchronised_keypoints(cameras, seen, np.random.default_rng(1))
    xy, conf = keypoints.xy.copy(), keypoints.confidence.copy()
    xy[2:, 2], conf[2:, 2] = np.nan, 0.0  # C3 sees the subject in two frames
    sparse = type(keypoints)(xy, conf, keypoints.layout, keypoints.names,
                             keypoints.camera_names, keypoints.detector)
    with pytest.raises(KeypointCalibrationError, match=r"camera 'C3': sees .* need 50"):
        calibrate_from_keypoints(sparse, cameras, stature)
    with pytest.raises(KeypointCalibrationError, match="keypoints of cameras"):
        calibrate_from_keypoints(keypoints, cameras[::-1], stature)


def test_calibrate_keypoints_command(small_sequence, tmp_path, capsys):
    with SequenceFolder.open(small_sequence) as seq:
        cameras, truth = seq.cameras, seq.groundtruth.joints
    npz = save_keypoints(tmp_path / "keypoints2d.npz", simulated_keypoints(
        cameras, truth, np.random.default_rng(0), noise_px=1.0))
    out = tmp_path / "calibration.toml"
    args = ["calibrate", "keypoints", str(small_sequence), "--out", str(out), "--keypoints",
            str(npz)]
    with pytest.warns(UserWarning, match=r"for \d\.\d s only.*at least 8 s of walking"):
        assert main(args) == 0, capsys.readouterr().err  # a short walk: said
    printed = capsys.readouterr().out
    assert all(f"{c.name}: RMS " in printed for c in cameras)
    centre_mm, rotation_deg, _, _ = errors(read_calibration(out), cameras)
    assert centre_mm.max() < 60 and rotation_deg.max() < 2.0, (centre_mm, rotation_deg)
    assert main(args) == 2 and "exists; pass --overwrite" in capsys.readouterr().err
    bare = shutil.copytree(small_sequence, tmp_path / "bare")
    (bare / "calibration.toml").unlink()
    (bare / "sequence.toml").write_text("fps = 60.0\n")
    args = ["calibrate", "keypoints", str(bare), "--out", str(bare / "calibration.toml"),
            "--keypoints", str(npz)]
    assert main(args) == 2 and "needs the subject's height" in capsys.readouterr().err
    assert main([*args, "--stature", "1.7"]) == 2
    assert "give --intrinsics FILE" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="at least 8 s"):
        assert main([*args, "--stature", "1.7", "--intrinsics",
                     str(small_sequence / "calibration.toml")]) == 0
    with SequenceFolder.open(bare) as seq:  # now a sequence that can be tracked
        assert seq.camera_names == [c.name for c in cameras]
