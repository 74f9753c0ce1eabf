"""Tracking with 2D keypoints: the automatic start, the keypoint term, loss and recovery.

The keypoints are simulated (ground truth projected with pixel noise, tests/simulated_keypoints.py)
so that the tests measure the tracker, not a detector.
"""

import shutil

import cv2
import numpy as np
import pytest

from eetrack.config.configfile import load_config
from eetrack.geometry.body import JOINT_NAMES, BodyShape
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.keypoint_layouts import JOINT_SOURCES, LAYOUTS
from eetrack.io.keypoints import Keypoints2D
from eetrack.io.sequence import SequenceFolder
from eetrack.reporting.evaluation import joint_errors_mm
from tests.simulated_keypoints import blackout, simulated_keypoints

QUICK = {"particles": 150, "layers": 4, "chamfer": {"edge_points": 40}, "seed": 1}


def _config(**values):
    return load_config(TrackConfig, None, {**QUICK, **values})


def _errors(result, gt):
    return joint_errors_mm(result.joints, gt.joints[result.frames]).mean(axis=1)


@pytest.fixture(scope="module")
def keypoints(small_sequence):
    with SequenceFolder.open(small_sequence) as seq:
        return simulated_keypoints(seq.cameras, seq.groundtruth.joints,
                                   np.random.default_rng(0), head=False)


def test_auto_start_lands_near_the_truth(small_sequence, keypoints):
    with SequenceFolder.open(small_sequence) as seq:
        result = track(seq, _config(init="auto"), range(0, 4), keypoints=keypoints)
        gt = seq.groundtruth
    assert result.start["mode"] == "auto" and result.start["completed_joints"] == ["head"]
    first = joint_errors_mm(result.joints[:1], gt.joints[:1]).mean()
    assert first < 30.0  # the bound for the first frame
    assert result.start["measured_frames"] == 4
    assert 0.9 * gt_stature(gt) < result.start["stature_m"] < 1.1 * gt_stature(gt)


def test_the_hip_width_of_blazepose_keypoints_is_the_reference_bodys(small_sequence, keypoints):
    """BlazePose's hips are not the joint centres; other layouts' hips are measured."""
    with SequenceFolder.open(small_sequence) as seq:
        blazepose = simulated_keypoints(seq.cameras, seq.groundtruth.joints,
                                        np.random.default_rng(0), head=False,
                                        layout="blazepose_33")
        own = track(seq, _config(init="auto"), range(0, 2), keypoints=keypoints)
        blaze = track(seq, _config(init="auto"), range(0, 2), keypoints=blazepose)
    assert "hip_width" not in own.start["assumed_lengths"]
    assert "hip_width" in blaze.start["assumed_lengths"]


def gt_stature(gt):
    return BodyShape.from_joints(gt.joints[0]).stature_m


def test_coarse_layers_at_full_density_are_the_full_layers(small_sequence, keypoints):
    # thinning by 1 keeps every point set: the coarse layers compute the same likelihood
    config = _config(coarse_fraction=0.0, init="auto")
    with SequenceFolder.open(small_sequence) as seq:
        full = track(seq, config, range(8), keypoints=keypoints)
        same = track(seq, _config(coarse_fraction=0.5, coarse_density=1.0, init="auto"), range(8),
                     keypoints=keypoints)
        thinned = track(seq, _config(coarse_fraction=0.5, coarse_density=0.4, init="auto"),
                        range(8), keypoints=keypoints)
        gt = seq.groundtruth
    np.testing.assert_array_equal(same.joints, full.joints)
    assert not np.array_equal(thinned.joints, full.joints)
    # every layer is still one evaluation per particle and camera; the keypoint runs' count
    assert np.all(thinned.evaluations_per_frame == 150 * 4 * 3) and thinned.particles == 150
    # and the thinned early layers still track (simulated keypoints: a few centimetres)
    assert _errors(thinned, gt)[1:].mean() < _errors(full, gt)[1:].mean() + 15.0


def test_default_start_uses_ground_truth_when_present(small_sequence, keypoints):
    with SequenceFolder.open(small_sequence) as seq:
        result = track(seq, _config(), range(0, 3), keypoints=keypoints)
    assert result.start["mode"] == "groundtruth"


def test_auto_start_without_keypoints_is_refused(small_sequence):
    with SequenceFolder.open(small_sequence) as seq, pytest.raises(ValueError,
                                                                   match="keypoints"):
        track(seq, _config(init="auto"), range(0, 3))


def test_keypoints_improve_a_starved_tracker(small_sequence, keypoints):
    """With few particles the edges alone drift; the keypoint term holds the pose."""
    with SequenceFolder.open(small_sequence) as seq:
        gt = seq.groundtruth
        frames = range(0, 16)
        edges = track(seq, _config(particles=60, layers=2, recovery={"enabled": False}),
                      frames)
        both = track(seq, _config(particles=60, layers=2, recovery={"enabled": False}),
                     frames, keypoints=keypoints)
    assert _errors(both, gt)[1:].mean() < 0.8 * _errors(edges, gt)[1:].mean()


def test_black_frames_are_survived(small_sequence, keypoints, tmp_path):
    """Ten black frames in every camera: the error returns to its level within 10 frames."""
    copy = shutil.copytree(small_sequence, tmp_path / "seq")
    dark = range(6, 12)  # 6 of the 24 frames (the 10 of a longer sequence)
    with SequenceFolder.open(copy) as seq:
        for folder in sorted((copy / "images").iterdir()):
            files = sorted(folder.iterdir())
            for t in dark:
                cv2.imwrite(str(files[t]), np.zeros((240, 320, 3), np.uint8))
    with SequenceFolder.open(copy) as seq:
        gt = seq.groundtruth
        result = track(seq, _config(init="auto"), range(0, 24),
                       keypoints=blackout(keypoints, dark))
    errors = _errors(result, gt)
    before, after = errors[1:6].mean(), errors[18:].mean()
    assert after < before + 15.0, (before, after)
    assert np.isnan(result.health_mm[[t - 1 for t in dark]]).all()  # no measure while dark


def test_a_lost_subject_is_noticed_and_recovered(small_sequence, keypoints):
    """A filter forced off the subject (its start moved by 40 cm) comes back via the keypoints."""
    with SequenceFolder.open(small_sequence) as seq:
        gt = seq.groundtruth
        moved = track(seq, _config(init="auto", start_frames=1), range(0, 8),
                      keypoints=_shift_first_frame(keypoints, seq.cameras, gt))
    assert moved.recovered_frames, "the loss was not noticed"
    assert _errors(moved, gt)[-3:].mean() < 80.0


def test_a_limb_lost_alone_restarts_alone(small_sequence, keypoints):
    """A start whose right arm is raised 20 cm (frame 0's keypoints) gets its arm back."""
    raised = ("r_elbow", "r_wrist")
    with SequenceFolder.open(small_sequence) as seq:
        gt = seq.groundtruth
        wrong = _shift_first_frame(keypoints, seq.cameras, gt, [0.0, 0.0, 0.2], raised)
        runs = {on: track(seq, _config(init="auto", start_frames=4, recovery={"limbs": on}),
                          range(0, 8), keypoints=wrong) for on in (True, False)}
    arm = [JOINT_NAMES.index(j) for j in raised]
    error = {on: joint_errors_mm(r.joints, gt.joints[r.frames])[:, arm].mean(axis=1)
             for on, r in runs.items()}
    assert runs[True].limb_restarted_frames and not runs[False].limb_restarted_frames
    assert not runs[True].recovered_frames, "the whole body was restarted"
    assert error[True][0] > 150.0  # the start took the raised arm
    assert error[True][3:].mean() < 60.0
    assert error[True][1:4].mean() < error[False][1:4].mean() - 30.0, error


def _shift_first_frame(keypoints, cameras, gt, offset=(0.4, 0.0, 0.0), joints=JOINT_NAMES):
    """Keypoints whose frame 0 shows ``joints`` moved by ``offset`` (a wrong start).

    By default the whole subject 40 cm to the side.
    """
    xy = keypoints.xy.copy()
    names = LAYOUTS[keypoints.layout]
    for j, joint in enumerate(JOINT_NAMES):
        sources = JOINT_SOURCES[keypoints.layout][joint]
        if len(sources) != 1 or joint == "head" or joint not in joints:
            continue
        k = names.index(sources[0])
        for c, cam in enumerate(cameras):
            xy[0, c, 0, k] = cam.project(gt.joints[0, j] + np.asarray(offset))
    return Keypoints2D(xy, keypoints.confidence, keypoints.layout, keypoints.names,
                       keypoints.camera_names, keypoints.detector)


def test_one_dead_camera_is_survived(small_sequence, keypoints):
    with SequenceFolder.open(small_sequence) as seq:
        gt = seq.groundtruth
        full = track(seq, _config(init="auto"), range(0, 14), keypoints=keypoints)
        dead = track(seq, _config(init="auto"), range(0, 14),
                     keypoints=blackout(keypoints, range(5, 24), cameras=2))
    assert _errors(dead, gt)[1:].mean() < _errors(full, gt)[1:].mean() + 20.0


def test_frames_before_the_first_keypoints_are_tracked_back_from_it(small_sequence, keypoints):
    """Keypoints in one camera only in frames 0-2 (a subject walking into view): nothing
    triangulates there, so the run starts at frame 3, tracks forward, then back from frame 3 to
    frame 0 on the images alone (a single view's keypoints choose no subject); every frame is
    covered, nearest the truth next to the start."""
    entering = blackout(keypoints, range(3), cameras=slice(1, None))
    with SequenceFolder.open(small_sequence) as seq:
        gt = seq.groundtruth
        result = track(seq, _config(init="auto"), range(0, 10), keypoints=entering)
        with pytest.raises(ValueError, match=r"frame 0: .* start at frame 3 .*forward only"):
            track(seq, _config(init="auto", method="ee"), range(0, 10), keypoints=entering)
    assert result.start["frame"] == 3
    assert list(result.frames) == list(range(10)) and result.joints.shape == (10, 15, 3)
    assert len(result.seconds_per_frame) == len(result.health_mm) == 9  # the start not tracked
    errors = _errors(result, gt)
    assert errors[2] < 40.0 and errors[:3].max() < 80.0, errors  # this test's small budget
    assert errors[2] < errors[1] < errors[0], errors  # tracked back: drifting from frame 3
    # the frames tracked back triangulate nothing: no measure of health there
    assert np.isnan(result.health_mm[:3]).all() and np.isfinite(result.health_mm[3:]).all()


def test_a_default_start_without_a_valid_true_pose_says_it_starts_from_keypoints(
        small_sequence, keypoints, tmp_path):
    """Ground truth whose first frame is NaN (marked valid or not): the start is automatic, and
    a warning says so instead of switching silently."""
    copy = shutil.copytree(small_sequence, tmp_path / "seq")
    with np.load(copy / "groundtruth.npz") as data:
        arrays = dict(data)
    arrays["joints"][0] = np.nan
    np.savez(copy / "groundtruth.npz", **arrays)
    with SequenceFolder.open(copy) as seq:
        with pytest.warns(UserWarning, match=r"groundtruth.npz: no valid pose at frame 0: the "
                          r"run starts from the 2D keypoints"):
            result = track(seq, _config(), range(0, 3), keypoints=keypoints)
    assert result.start["mode"] == "auto"


def test_the_first_frames_are_tracked_again_back_from_a_settled_frame(small_sequence, keypoints):
    """settle_frames = 4 with the left wrist undetected in frame 0, so that the start pose
    completes it from another frame: after the run, frames 0-3 are tracked a second time, back
    from frame 4's estimate. The later frames are the first pass's, the first ones change, and
    the costs of both passes are counted. A start whose pose completed only what the detector
    never gives (the head top), or from ground truth, is not tracked again."""
    xy, conf = keypoints.xy.copy(), keypoints.confidence.copy()
    wrist = keypoints.names.index(JOINT_SOURCES[keypoints.layout]["l_wrist"][0])
    xy[0, :, :, wrist], conf[0, :, :, wrist] = np.nan, 0.0
    no_wrist = Keypoints2D(xy, conf, keypoints.layout, keypoints.names, keypoints.camera_names,
                           keypoints.detector)
    plain = {"init": "auto", "refine": {"enabled": False}}

    def run(kp, **values):
        return track(seq, _config(**values), range(0, 8), keypoints=kp)

    with SequenceFolder.open(small_sequence) as seq:
        once, twice = (run(no_wrist, settle_frames=n, **plain) for n in (0, 4))
        complete, complete0 = (run(keypoints, settle_frames=n, **plain) for n in (4, 0))
        truth, truth0 = (run(keypoints, settle_frames=n, init="groundtruth") for n in (4, 0))
    assert twice.start["completed_joints"] == ["l_wrist", "head"]
    assert twice.start["settled_frames"] == 4  # report.json says so
    assert once.start["settled_frames"] == complete.start["settled_frames"] == 0
    np.testing.assert_array_equal(twice.joints[4:], once.joints[4:])
    assert all(not np.array_equal(twice.joints[t], once.joints[t]) for t in range(4))
    per_frame = 150 * 4 * 3  # particles x layers x cameras
    assert once.evaluations_per_frame.sum() == 7 * per_frame
    assert twice.evaluations_per_frame.sum() == (7 + 4) * per_frame
    assert len(twice.seconds_per_frame) == len(twice.health_mm) == 7
    assert twice.seconds_per_frame.sum() > once.seconds_per_frame.sum()
    assert complete.start["completed_joints"] == ["head"]
    np.testing.assert_array_equal(complete.joints, complete0.joints)
    np.testing.assert_array_equal(truth.joints, truth0.joints)
