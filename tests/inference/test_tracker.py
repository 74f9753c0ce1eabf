"""End-to-end tracking on a rendered sequence: accuracy, budgets, determinism, bad input."""

import dataclasses

import numpy as np
import pytest

from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder
from eetrack.reporting.evaluation import summarise

FAST = TrackConfig(method="apf", particles=150, layers=5)


@pytest.fixture(scope="module")
def apf_run(small_sequence):
    with SequenceFolder.open(small_sequence) as seq:
        return seq.groundtruth, track(seq, FAST, range(16))


def test_apf_tracks_a_rendered_walk(apf_run):
    gt, result = apf_run
    summary = summarise(result.joints[1:], gt.joints[1:16], gt.valid[1:16])
    # standing still at the initial pose: the error the tracker must beat by far
    static = summarise(np.repeat(gt.joints[:1], 15, axis=0), gt.joints[1:16], gt.valid[1:16])
    assert static.mean_error_mm > 150.0
    # a small budget on small images: the subject is followed, never lost
    assert summary.mean_error_mm < 75.0
    assert summary.max_frame_error_mm < 120.0
    assert summary.mean_error_mm < 0.4 * static.mean_error_mm
    # the initial frame is the ground truth fitted by inverse kinematics
    np.testing.assert_allclose(result.joints[0], gt.joints[0], atol=2e-3)


def test_evaluation_counts_are_particles_times_layers_times_cameras(apf_run):
    _, result = apf_run
    assert result.frames.tolist() == list(range(16))
    assert np.all(result.evaluations_per_frame == 150 * 5 * 3)
    assert result.seconds_per_frame.shape == (15,)


def test_pf_spends_its_budget_and_is_reproducible(small_sequence):
    config = TrackConfig(method="pf", particles=300, seed=4)
    with SequenceFolder.open(small_sequence) as seq:
        a = track(seq, config, range(4))
        b = track(seq, config, range(4))
        c = track(seq, dataclasses.replace(config, seed=5), range(4))
    assert np.all(a.evaluations_per_frame == 300 * 3)
    np.testing.assert_array_equal(a.joints, b.joints)
    assert not np.array_equal(a.joints, c.joints)


def test_without_keypoints_every_layer_weights_with_the_full_point_sets():
    # the paper's image-only setting keeps its template and its full layers
    assert FAST.coarse_fraction > 0 and FAST.coarse_layers_for(False) == 0
    assert FAST.coarse_layers_for(True) == min(int(FAST.coarse_fraction * 5), 3)
    # two full layers end every frame: two layers leave none for a coarse one
    assert dataclasses.replace(FAST, layers=2).coarse_layers_for(True) == 0
    assert TrackConfig().particles_for(False) == 800 and TrackConfig().particles_for(True) < 800
    assert TrackConfig(particles=123).particles_for(True) == 123


@pytest.mark.parametrize(("fields", "message"), [
    ({"coarse_fraction": 1.0}, "coarse_fraction must lie in"),
    ({"coarse_fraction": -0.1}, "coarse_fraction"),
    ({"coarse_density": 0.0}, "coarse_density"),
    ({"coarse_density": 1.5}, "coarse_density"),
])
def test_bad_coarse_layers_are_refused(fields, message):
    with pytest.raises(ValueError, match=message):
        TrackConfig(layers=5, **fields)


def test_tracking_needs_ground_truth_at_the_first_frame(small_sequence, tmp_path):
    with SequenceFolder.open(small_sequence) as seq:
        gt = seq.groundtruth
        valid = gt.valid.copy()
        valid[3] = False
        seq.groundtruth = dataclasses.replace(gt, valid=valid)
        with pytest.raises(ValueError, match="valid ground truth at frame 3"):
            track(seq, dataclasses.replace(FAST, init="groundtruth"), range(3, 8))
        # the default start falls back to the keypoints, which this sequence does not have
        with pytest.raises(ValueError, match="--init auto needs 2D keypoints"), \
                pytest.warns(UserWarning, match="no valid pose at frame 3"):
            track(seq, FAST, range(3, 8))
        with pytest.raises(ValueError, match="at least two frames"):
            track(seq, FAST, range(0, 1))


def test_unknown_method_is_rejected():
    with pytest.raises(ValueError, match="method must be one of"):
        TrackConfig(method="icp")


def test_end_effector_method_counts_pose_and_limb_budgets(small_sequence):
    from eetrack.inference.endeffector_config import EndEffectorConfig

    config = TrackConfig(method="ee", particles=100, layers=3,
                         endeffectors=EndEffectorConfig.flat(particles=30, layers=2))
    with SequenceFolder.open(small_sequence) as seq:
        gt = seq.groundtruth
        result = track(seq, config, range(10))
    limb = 4 * 30 * 2 * 3
    assert np.all(result.limb_evaluations_per_frame == limb)
    assert np.all(result.evaluations_per_frame == 100 * 3 * 3 + limb)
    assert result.limbs.shape == (10, 4, 2, 3)
    # the limb filters follow the elbows and knees (l_elbow, r_elbow, l_knee, r_knee)
    truth = gt.joints[1:10][:, [3, 6, 9, 12]]
    assert np.linalg.norm(result.limbs[1:, :, 0] - truth, axis=-1).mean() < 0.08
    summary = summarise(result.joints[1:], gt.joints[1:10], gt.valid[1:10])
    assert summary.mean_error_mm < 75.0


def test_end_effector_output_is_the_pose_fused_with_the_limbs(small_sequence):
    from eetrack.geometry.limbs import LIMB_JOINTS
    from eetrack.inference.endeffector_config import EndEffectorConfig
    from eetrack.inference.tracker import state_model

    runs = {}
    for fuse in (True, False):
        config = TrackConfig(method="ee", particles=60, layers=2,
                             endeffectors=EndEffectorConfig.flat(particles=20, layers=2, fuse=fuse))
        with SequenceFolder.open(small_sequence) as seq:
            result = track(seq, config, range(5))
            model = state_model(config, result.shape, seq.fps)
        runs[fuse] = result, model.joints(result.poses)
    result, pose_only = runs[False]
    np.testing.assert_allclose(result.joints, pose_only)  # the paper's output
    assert result.limbs_fused is None
    result, pose_only = runs[True]
    assert result.limbs_fused.shape == (4, 4) and result.limbs_fused.dtype == bool
    limb_joints = LIMB_JOINTS.ravel()
    others = np.setdiff1d(np.arange(15), limb_joints)
    np.testing.assert_allclose(result.joints[1:, others], pose_only[1:, others], atol=1e-9)
    estimate = result.limbs[1:].reshape(-1, 8, 3)
    fused_gap = np.linalg.norm(result.joints[1:, limb_joints] - estimate, axis=-1)
    pose_gap = np.linalg.norm(pose_only[1:, limb_joints] - estimate, axis=-1)
    assert fused_gap.mean() < 0.7 * pose_gap.mean()
    # the precision-weighted mean moves every limb joint toward the estimate; re-imposing the
    # segment lengths down the chain (a wrist follows its elbow) may push a few back a little
    assert np.mean(fused_gap <= pose_gap + 1e-3) >= 0.9 and np.all(fused_gap <= pose_gap + 5e-3)
