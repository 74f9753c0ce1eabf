"""The offline refinement of a trajectory: closer to the truth than its start, bones kept."""

import numpy as np
import pytest

from eetrack.config.configfile import load_config
from eetrack.inference.refine import BONES, RefineConfig, _sparsity, refine_trajectory
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder


@pytest.fixture(scope="module")
def scene(small_sequence):
    """The small walk's truth, cameras and noisy keypoints (a few of them grossly wrong)."""
    with SequenceFolder.open(small_sequence) as seq:
        truth, cameras, fps = seq.groundtruth.joints.copy(), seq.cameras, seq.fps
    rng = np.random.default_rng(7)
    xy = np.stack([cam.project(truth) for cam in cameras], axis=1)  # (T, C, 15, 2)
    xy = xy + rng.normal(0, 1.5, xy.shape)
    confidence = rng.uniform(0.5, 1.0, xy.shape[:-1])
    wrong = rng.random(confidence.shape) < 0.03  # a bystander's hand, a swapped limb
    xy[wrong] += rng.normal(0, 40, (wrong.sum(), 2))
    absent = rng.random(confidence.shape) < 0.05
    xy[absent], confidence[absent] = np.nan, 0.0
    # the filter's estimate: the truth with a slowly varying error of about 3 cm per joint
    drift = np.cumsum(rng.normal(0, 0.006, truth.shape), axis=0)
    start = truth + drift - drift.mean(axis=0) + rng.normal(0, 0.01, truth.shape[1:])
    return truth, cameras, fps, xy, confidence, start


def error_mm(joints, truth):
    return 1000 * np.linalg.norm(joints - truth, axis=-1).mean()


def test_the_refined_trajectory_is_closer_to_the_truth_and_keeps_its_bones(scene):
    truth, cameras, fps, xy, confidence, start = scene
    refined, info = refine_trajectory(start, xy, confidence, cameras, fps)
    assert refined.shape == truth.shape
    assert error_mm(refined, truth) < 0.6 * error_mm(start, truth), (
        error_mm(refined, truth), error_mm(start, truth))
    assert error_mm(refined, truth) < 15
    assert info["cost_after"] < info["cost_before"] and info["keypoints_used"] > 0
    # the bones keep the start's lengths (a rigid body; a soft constraint of sigma 1 cm)
    lengths = np.linalg.norm(refined[:, BONES[:, 0]] - refined[:, BONES[:, 1]], axis=-1)
    expected = np.median(np.linalg.norm(start[:, BONES[:, 0]] - start[:, BONES[:, 1]],
                                        axis=-1), axis=0)
    deviation = np.abs(lengths - expected)
    assert np.median(deviation) < 0.003 and np.quantile(deviation, 0.95) < 0.01


def test_without_keypoints_the_start_stays(scene):
    _, cameras, fps, xy, _, start = scene
    refined, info = refine_trajectory(start, xy, np.zeros(xy.shape[:-1]), cameras, fps)
    assert info["keypoints_used"] == 0
    # bones, smoothness and the anchor alone move the start a little, never far
    assert 1000 * np.abs(refined - start).max() < 30


def test_the_jacobian_sparsity_holds_every_dependency(scene):
    """The pattern given to the solver against a dense finite-difference Jacobian."""
    _, cameras, fps, xy, confidence, start = scene
    T = 4
    xy, confidence, start = xy[:T], confidence[:T], start[:T]
    from eetrack.inference import refine

    captured = {}
    real = refine.least_squares

    def spy(fun, x0, jac_sparsity, **kwargs):
        captured["fun"], captured["x0"], captured["pattern"] = fun, x0, jac_sparsity
        return real(fun, x0, jac_sparsity=jac_sparsity, **{**kwargs, "max_nfev": 1})

    refine.least_squares = spy
    try:
        refine_trajectory(start, xy, confidence, cameras, fps)
    finally:
        refine.least_squares = real
    fun, x0 = captured["fun"], captured["x0"]
    pattern = captured["pattern"].toarray() > 0
    base = fun(x0)
    dense = np.zeros((base.size, x0.size), bool)
    for i in range(x0.size):
        step = np.zeros_like(x0)
        step[i] = 1e-6
        dense[:, i] = np.abs(fun(x0 + step) - base) > 1e-9
    assert pattern.shape == dense.shape
    assert not (dense & ~pattern).any()  # nothing the solver is not told about
    assert pattern.sum() < 3 * dense.sum()  # and no gross over-statement


def test_sparsity_of_a_short_trial_has_no_acceleration_rows():
    pattern = _sparsity(2, (np.array([0, 1]), np.array([3, 4])), len(BONES))
    assert pattern.shape == (2 * 2 + 2 * len(BONES) + 2 * 15 * 3, 2 * 15 * 3)


def test_track_refines_only_with_keypoints_and_the_section_loads(small_sequence, tmp_path):
    config = TrackConfig(particles=60, layers=2, seed=1)
    with SequenceFolder.open(small_sequence) as seq:
        result = track(seq, config, range(4))
    assert result.refinement is None  # no keypoints: the filter's joints as they are
    path = tmp_path / "c.toml"
    path.write_text("[refine]\nenabled = false\nacceleration_m_s2 = 12.5\n")
    loaded = load_config(TrackConfig, path)
    assert loaded.refine == RefineConfig(enabled=False, acceleration_m_s2=12.5)
    with pytest.raises(ValueError, match="bone_sigma_m"):
        RefineConfig(bone_sigma_m=0)


def test_track_with_keypoints_refines_its_joints(small_sequence):
    from tests.simulated_keypoints import simulated_keypoints

    with SequenceFolder.open(small_sequence) as seq:
        keypoints = simulated_keypoints(seq.cameras, seq.groundtruth.joints,
                                        np.random.default_rng(3))
        config = TrackConfig(particles=60, layers=2, seed=1)
        plain = track(seq, TrackConfig(particles=60, layers=2, seed=1,
                                       refine=RefineConfig(enabled=False)),
                      range(8), keypoints=keypoints)
        refined = track(seq, config, range(8), keypoints=keypoints)
        truth = seq.groundtruth.joints[refined.frames]
    assert plain.refinement is None and refined.refinement["keypoints_used"] > 0
    assert np.array_equal(plain.poses, refined.poses)  # the filter ran the same
    assert error_mm(refined.joints[1:], truth[1:]) < error_mm(plain.joints[1:], truth[1:])
