"""eetrack sync: the cameras' time offsets from the keypoints, on walks seen out of step.

A procedural walk is drawn at four times the frame rate and each camera sees it from its own start
(:func:`eetrack.synthetic.sequences.shifted_walk`), so whole and fractional offsets are known
exactly; the simulated detector projects the joints with pixel noise.
"""

import numpy as np
import pytest

from eetrack.calibration import sync
from eetrack.calibration.offsets import OffsetsError, read_offsets, write_offsets
from eetrack.calibration.sync import SyncError, estimate_offsets
from eetrack.synthetic.sequences import default_cameras, shifted_walk
from tests.simulated_keypoints import unsynchronised_keypoints

CASES = [(0, [0.0, 3.0, -2.0, 5.0]), (1, [0.0, 2.25, -1.5, 4.75]), (2, [0.0, -6.5, 0.25, 1.0])]


def walk_keypoints(seed, offsets, n_frames=150, noise_px=1.5, cameras=None):
    cameras = cameras or default_cameras(len(offsets))
    _, seen, _ = shifted_walk(n_frames, offsets, seed=seed)
    rng = np.random.default_rng(seed + 100)
    return unsynchronised_keypoints(cameras, seen, rng, noise_px), cameras


@pytest.mark.parametrize(("seed", "truth"), CASES)
def test_offsets_within_half_a_frame(seed, truth):
    keypoints, cameras = walk_keypoints(seed, truth)
    result = estimate_offsets(keypoints, cameras, 10, np.random.default_rng(0))
    assert result.offsets[0] == 0.0 and result.uncertainty[0] == 0.0
    assert np.abs(result.offsets - truth).max() < 0.5, result.offsets
    assert np.isfinite(result.uncertainty).all() and (result.uncertainty[1:] > 0).all()
    assert len(result.pairs) >= 3  # enough pairs to link every camera to the first


def test_a_constant_keypoint_bias_of_every_view_does_not_move_the_offsets(monkeypatch):
    """Keypoints 4 px off the joints, differently per view and joint (a detector's bias).

    Along the direction of motion such a bias looks like a time shift to the epipolar cost of a
    pair: the pairs alone are off by more than half a frame; the refinement against the other
    views, which takes each view's constant bias off, is not.
    """
    truth = CASES[0][1]
    keypoints, cameras = walk_keypoints(0, truth)
    bias = np.random.default_rng(7).normal(0, 4.0, (1, *keypoints.xy.shape[1:]))
    biased = type(keypoints)(keypoints.xy + bias, keypoints.confidence, keypoints.layout,
                             keypoints.names, keypoints.camera_names, keypoints.detector)
    result = estimate_offsets(biased, cameras, 10, np.random.default_rng(0))
    assert np.abs(result.offsets - truth).max() < 0.5, result.offsets
    monkeypatch.setattr(sync, "_refined", lambda *args: None)  # the pairs' offsets only
    pairs_only = estimate_offsets(biased, cameras, 10, np.random.default_rng(0))
    assert np.abs(pairs_only.offsets - truth).max() > 0.5, pairs_only.offsets


def test_the_reference_is_the_first_camera():
    """Offsets shift with the reference: swapping which camera is first negates its offset."""
    truth = [0.0, 3.0, -2.0, 5.0]
    keypoints, cameras = walk_keypoints(0, truth)
    forward = estimate_offsets(keypoints, cameras, 10, np.random.default_rng(0))
    order = [1, 0, 2, 3]
    swapped_kp = type(keypoints)(keypoints.xy[:, order], keypoints.confidence[:, order],
                                 keypoints.layout, keypoints.names,
                                 tuple(keypoints.camera_names[i] for i in order),
                                 keypoints.detector)
    backward = estimate_offsets(swapped_kp, [cameras[i] for i in order], 10,
                                np.random.default_rng(0))
    np.testing.assert_allclose(backward.offsets, forward.offsets[order] - forward.offsets[1],
                               atol=0.1)


def test_no_motion_is_refused():
    keypoints, cameras = walk_keypoints(0, [0.0, 1.0, 2.0])
    still = np.repeat(keypoints.xy[:1], keypoints.n_frames, axis=0)
    still = still + np.random.default_rng(1).normal(0, 1.0, still.shape)
    frozen = type(keypoints)(still, keypoints.confidence, keypoints.layout, keypoints.names,
                             keypoints.camera_names, keypoints.detector)
    with pytest.raises(SyncError, match="too little motion"):
        estimate_offsets(frozen, cameras, 10, np.random.default_rng(0))


def test_too_few_shared_keypoints_are_refused():
    keypoints, cameras = walk_keypoints(0, [0.0, 1.0, 2.0])
    xy, conf = keypoints.xy.copy(), keypoints.confidence.copy()
    xy[5:, 2], conf[5:, 2] = np.nan, 0.0  # camera C3 sees the subject in 5 frames only
    sparse = type(keypoints)(xy, conf, keypoints.layout, keypoints.names,
                             keypoints.camera_names, keypoints.detector)
    with pytest.raises(SyncError, match=r"camera 'C3': too few valid keypoints shared"):
        estimate_offsets(sparse, cameras, 10, np.random.default_rng(0))


def test_bad_search_ranges_and_single_camera():
    keypoints, cameras = walk_keypoints(0, [0.0, 1.0], n_frames=30)
    with pytest.raises(SyncError, match="must be below"):
        estimate_offsets(keypoints, cameras, 40, np.random.default_rng(0))
    one = type(keypoints)(keypoints.xy[:, :1], keypoints.confidence[:, :1], keypoints.layout,
                          keypoints.names, keypoints.camera_names[:1], keypoints.detector)
    with pytest.raises(SyncError, match="one camera"):
        estimate_offsets(one, cameras[:1], 5, np.random.default_rng(0))


def test_offsets_file_round_trip(tmp_path):
    keypoints, cameras = walk_keypoints(1, [0.0, 2.25, -1.5])
    result = estimate_offsets(keypoints, cameras, 10, np.random.default_rng(0))
    path = write_offsets(tmp_path / "offsets.toml", result)
    read = read_offsets(path)
    assert list(read) == ["C1", "C2", "C3"]
    np.testing.assert_allclose(list(read.values()), result.offsets, atol=1e-4)
    (tmp_path / "bad.toml").write_text("[offsets]\nC1 = 0\nC2 = true\n")
    with pytest.raises(OffsetsError, match="must be numbers"):
        read_offsets(tmp_path / "bad.toml")
    (tmp_path / "none.toml").write_text("reference = 'C1'\n")
    with pytest.raises(OffsetsError, match=r"no \[offsets\] table"):
        read_offsets(tmp_path / "none.toml")
    with pytest.raises(OffsetsError, match="no such offsets file"):
        read_offsets(tmp_path / "missing.toml")
