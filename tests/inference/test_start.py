"""The automatic start: the body measured on triangulated joints, missing joints completed."""

from types import SimpleNamespace

import numpy as np
import pytest

from eetrack.geometry.body import (
    JOINT_NAMES,
    REFERENCE_LENGTHS_M,
    BodyShape,
    J,
    forward_kinematics,
)
from eetrack.geometry.cameras import Camera
from eetrack.inference.start import KEYPOINT_WIDTHS, WIDTHS, complete_joints, measure_body
from tests.poses import make_pose


def _walk(shape, n=20, rng=None, jitter_rad=0.05):
    poses = np.repeat(make_pose()[None], n, axis=0)
    poses[:, 0] = np.linspace(0, 1, n)
    poses[:, 6:] += (rng or np.random.default_rng(0)).normal(0, jitter_rad, (n, 30))
    return forward_kinematics(poses, shape)


def test_measured_lengths_are_the_medians_of_noisy_joints():
    rng = np.random.default_rng(1)
    truth = BodyShape(lengths={**BodyShape().lengths, "l_forearm": 0.27, "torso": 0.52})
    joints = _walk(truth, rng=rng) + rng.normal(0, 0.01, (20, 15, 3))
    joints[3, J["l_wrist"]] = np.nan  # a joint not triangulated in one frame
    joints[5] = np.nan  # a frame without any
    shape, frames, assumed = measure_body(joints)
    assert frames == 19 and assumed == ()
    for name, length in truth.lengths.items():
        assert shape.lengths[name] == pytest.approx(length, abs=0.01), name


def test_a_missing_head_top_gets_a_scaled_reference_length():
    truth = BodyShape()
    joints = _walk(truth)
    joints[:, J["head"]] = np.nan  # BlazePose, BODY_25, COCO: no head top
    shape, _, _ = measure_body(joints)
    assert shape.lengths["head"] == pytest.approx(truth.lengths["head"], rel=0.1)
    completed, names = complete_joints(joints, 4, shape)
    assert names == ("head",)
    up = completed[J["head"]] - completed[J["thorax"]]
    assert np.linalg.norm(up) == pytest.approx(shape.lengths["head"])
    assert up[2] > 0.9 * np.linalg.norm(up)  # above the thorax for an upright subject


def test_completion_takes_a_joint_from_the_nearest_frame_or_the_reference():
    shape = BodyShape()
    joints = _walk(shape, jitter_rad=0.005)  # a smooth walk: neighbours are alike
    partial = joints.copy()
    partial[6:9, J["r_ankle"]] = np.nan
    completed, names = complete_joints(partial, 7, shape)
    assert names == ("r_ankle",)
    assert np.linalg.norm(completed[J["r_ankle"]] - joints[7, J["r_ankle"]]) < 0.03
    with_ref, _ = complete_joints(partial, 7, shape, joints[7])
    assert np.linalg.norm(with_ref[J["r_ankle"]] - joints[7, J["r_ankle"]]) < 0.01
    # the segment lengths of the body are imposed
    assert np.linalg.norm(with_ref[J["r_ankle"]] - with_ref[J["r_knee"]]) == pytest.approx(
        shape.lengths["r_shin"])


def test_an_unusable_start_is_reported():
    joints = np.full((5, 15, 3), np.nan)
    with pytest.raises(ValueError, match="cannot be measured"):
        measure_body(joints)
    shape = BodyShape()
    partial = _walk(shape)
    partial[:, J["thorax"]] = np.nan
    with pytest.raises(ValueError, match="thorax"):
        complete_joints(partial, 0, shape)
    assert len(JOINT_NAMES) == 15


def test_the_sequence_body_table_applies_as_for_a_ground_truth_start():
    folder = SimpleNamespace(  # what body_shape_for reads of a sequence folder
        body={"stature_m": 1.6, "lengths": {"l_forearm": 0.3}, "radii": {"head": [0.1, 0.1]}})
    shape, _, _ = measure_body(_walk(BodyShape()), folder)
    assert shape.lengths["l_forearm"] == 0.3
    assert shape.radii["head"] == (0.1, 0.1)
    unscaled = BodyShape.from_joints(_walk(BodyShape())[0])  # a 1.75 m reference body
    assert shape.radii["torso"][0] < unscaled.radii["torso"][0]  # radii scaled to 1.6 m


def test_two_cameras_each_arm_seen_once_measure_one_side_by_the_other():
    """With two cameras on either side, each arm triangulates in no frame, the legs in some."""
    truth = BodyShape(lengths={**BodyShape().lengths, "l_thigh": 0.46, "r_shin": 0.40})
    joints = _walk(truth)
    joints[:, J["head"]] = np.nan
    arms = [J[f"{s}_{j}"] for s in "lr" for j in ("elbow", "wrist")]
    joints[:, arms] = np.nan
    joints[::2, J["l_knee"]] = np.nan  # 10 joints at most: no frame has 12
    joints[1::2, J["r_ankle"]] = np.nan
    shape, frames, assumed = measure_body(joints)
    assert frames == 20
    # what no frame triangulates is said to be assumed
    assert set(assumed) == {"head", "l_upperarm", "r_upperarm", "l_forearm", "r_forearm"}
    # a leg measured on one side in some frames and on the other in the rest
    assert shape.lengths["l_thigh"] == pytest.approx(np.median([0.46] * 10 + [0.43] * 10),
                                                     abs=0.02)
    # the arms, measured nowhere, take the reference lengths scaled with the body
    scale = shape.lengths["head"] / BodyShape().lengths["head"]
    assert shape.lengths["l_forearm"] == pytest.approx(BodyShape().lengths["l_forearm"] * scale)
    completed, names = complete_joints(joints, 3, shape)
    assert set(names) == {"head", "l_elbow", "l_wrist", "r_elbow", "r_wrist", "r_ankle"}
    # hanging below the shoulders at the body's lengths
    for side in "lr":
        shoulder, elbow = completed[J[f"{side}_shoulder"]], completed[J[f"{side}_elbow"]]
        assert elbow[2] < shoulder[2] - 0.2
        assert np.linalg.norm(elbow - shoulder) == pytest.approx(
            shape.lengths[f"{side}_upperarm"], abs=1e-6)


def _ring(azimuths_deg, distance_m=4.5):
    """Cameras at these azimuths around the walk (about the origin), looking at its middle."""
    return [Camera.look_at(f"c{k}", (640, 480), 760.0,
                           (distance_m * np.cos(np.radians(a)), distance_m * np.sin(np.radians(a)),
                            1.2), (0.5, 0.0, 1.0))
            for k, a in enumerate(azimuths_deg)]


def test_widths_two_facing_cameras_cannot_measure_come_from_the_reference_body():
    """Two cameras 150 degrees apart see the hips and shoulders along both their depths."""
    truth = BodyShape(lengths={**BodyShape().lengths, "hip_width": 0.12, "l_clavicle": 0.1,
                               "r_clavicle": 0.1, "torso": 0.55})  # as BlazePose's came out
    joints = _walk(truth)
    facing = _ring([100.0, 250.0])  # on either side of a walk along x
    shape, _, assumed = measure_body(joints, cameras=facing)
    assert assumed == WIDTHS
    around = _ring([10.0, 100.0, 190.0])
    measured, _, none = measure_body(joints, cameras=around)
    assert none == ()  # cameras 90 degrees apart measure them
    scale = (measured.lengths["torso"] + measured.lengths["l_thigh"]) / (
        REFERENCE_LENGTHS_M["torso"] + REFERENCE_LENGTHS_M["l_thigh"])
    for name in WIDTHS:
        assert measured.lengths[name] == pytest.approx(truth.lengths[name], abs=0.005)
        assert shape.lengths[name] == pytest.approx(REFERENCE_LENGTHS_M[name] * scale)
    # BlazePose's hips are not the joint centres: its hip width is the reference's, whatever
    # the cameras; other layouts' are measured
    blazepose, _, hips = measure_body(joints, cameras=around, layout="blazepose_33")
    assert hips == KEYPOINT_WIDTHS["blazepose_33"] == ("hip_width",)
    assert blazepose.lengths["hip_width"] == shape.lengths["hip_width"]
    assert blazepose.lengths["l_clavicle"] == measured.lengths["l_clavicle"]
    body25, _, none = measure_body(joints, cameras=around, layout="body_25")
    assert none == () and body25.lengths == measured.lengths
    for name in ("torso", "l_thigh", "r_forearm"):  # along the body: measured as before
        assert shape.lengths[name] == measured.lengths[name]
    # a width the sequence's body table gives is kept
    folder = SimpleNamespace(body={"lengths": {"hip_width": 0.3}})
    given, _, assumed = measure_body(joints, folder, facing)
    assert given.lengths["hip_width"] == 0.3 and assumed == ("l_clavicle", "r_clavicle")
