"""Retargeting to a body (segment directions kept, lengths imposed) and the root frame."""

import numpy as np
import pytest

from eetrack.geometry.body import (
    DOF_INDEX,
    LENGTH_JOINTS,
    BodyShape,
    J,
    forward_kinematics,
    root_rotation,
)
from eetrack.geometry.kinematics import (
    impose_lengths,
    retarget,
    root_frame,
    root_from_joints,
    rpy_from_rotation,
)
from eetrack.mocap.joints import load_mocap
from eetrack.synthetic.gait import GaitParameters, walking_poses

#: (joint, parent) of every segment but the hips, whose directions retargeting keeps
SEGMENTS = [("thorax", "pelvis"), ("head", "thorax"), ("l_shoulder", "thorax"),
            ("r_shoulder", "thorax"), ("l_elbow", "l_shoulder"), ("r_elbow", "r_shoulder"),
            ("l_wrist", "l_elbow"), ("r_wrist", "r_elbow"), ("l_knee", "l_hip"),
            ("r_knee", "r_hip"), ("l_ankle", "l_knee"), ("r_ankle", "r_knee")]


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def lengths_of(joints):
    return {name: np.linalg.norm(joints[..., J[a], :] - joints[..., J[b], :], axis=-1)
            for name, (a, b) in LENGTH_JOINTS.items()}


def gait_joints(seed=3, n_frames=120, fps=60.0):
    rng = np.random.default_rng(seed)
    poses, shape = walking_poses(GaitParameters.random(rng), n_frames, fps, rng)
    return forward_kinematics(poses, shape), shape, poses


def test_retarget_imposes_lengths_and_keeps_directions():
    rng = np.random.default_rng(0)
    joints = rng.normal(scale=0.4, size=(50, 15, 3))
    shape = BodyShape()
    out = retarget(joints, shape)
    assert out.shape == joints.shape
    for name, measured in lengths_of(out).items():
        np.testing.assert_allclose(measured, shape.lengths[name], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out[:, J["pelvis"]], joints[:, J["pelvis"]])
    for joint, parent in [*SEGMENTS, ("l_hip", "r_hip")]:
        before = unit(joints[:, J[joint]] - joints[:, J[parent]])
        after = unit(out[:, J[joint]] - out[:, J[parent]])
        np.testing.assert_allclose(after, before, atol=1e-12, err_msg=f"{parent}-{joint}")
    hips_mid = 0.5 * (out[:, J["l_hip"]] + out[:, J["r_hip"]])
    np.testing.assert_allclose(hips_mid, out[:, J["pelvis"]], atol=1e-12)
    # one frame, and the unchecked tree walk used by the state model, agree
    np.testing.assert_array_equal(retarget(joints[7], shape), out[7])
    np.testing.assert_array_equal(impose_lengths(joints[None], shape)[0], out)


def test_retarget_to_own_body_changes_little():
    joints, shape, _ = gait_joints()
    measured = BodyShape.from_joints(joints)
    out = retarget(joints, measured)
    assert np.abs(out - joints).max() < 1e-3
    # a different body changes the joints by the length differences
    taller = BodyShape(lengths={k: 1.1 * v for k, v in shape.lengths.items()})
    moved = np.linalg.norm(retarget(joints, taller) - joints, axis=-1)
    assert moved[:, J["head"]].min() > 0.05


def test_retarget_cmu_walk_to_own_body_changes_little(shared_data):
    clip = load_mocap(shared_data / "mocap" / "cmu-walks" / "002_01.bvh")
    shape = BodyShape.from_joints(clip.joints)
    moved = np.linalg.norm(retarget(clip.joints, shape) - clip.joints, axis=-1)
    # directions are kept, so a joint moves at most by the summed length errors of its chain
    # (the Reallusion spine flexes: pelvis-thorax varies by 4 mm, every other bone < 0.3 mm)
    error = {name: np.abs(v - shape.lengths[name]) for name, v in lengths_of(clip.joints).items()}
    error["hip_width"] = error["hip_width"] / 2
    parent = {joint: (p, name) for (joint, p), name in zip(
        [*SEGMENTS, ("l_hip", "pelvis"), ("r_hip", "pelvis")], [
            "torso", "head", "l_clavicle", "r_clavicle", "l_upperarm", "r_upperarm",
            "l_forearm", "r_forearm", "l_thigh", "r_thigh", "l_shin", "r_shin", "hip_width",
            "hip_width"], strict=True)}
    for joint in parent:
        bound, j = np.zeros(clip.n_frames), joint
        while j in parent:
            j, name = parent[j]
            bound += error[name]
        assert np.all(moved[:, J[joint]] <= bound + 1e-9), joint
    legs = [J[n] for n in ("l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle")]
    assert moved[:, legs].max() < 1e-3  # constant leg lengths: the legs stay put
    assert moved.max() < 5e-3


def test_retarget_rejects_bad_input():
    shape = BodyShape()
    joints = np.random.default_rng(1).normal(size=(4, 15, 3))
    with pytest.raises(ValueError, match="shape"):
        retarget(joints[:, :14], shape)
    bad = joints.copy()
    bad[2, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        retarget(bad, shape)
    bad = joints.copy()
    bad[1, J["l_elbow"]] = bad[1, J["l_shoulder"]]
    with pytest.raises(ValueError, match=r"l_upperarm.*frame 1"):
        retarget(bad, shape)


def test_root_frame_matches_inverse_kinematics():
    joints, _, _ = gait_joints()
    r, R = root_frame(joints)
    assert r.shape == (120, 3) and R.shape == (120, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    o = rpy_from_rotation(R)
    for t in (0, 45, 119):
        expected = root_from_joints(joints[t].copy())
        np.testing.assert_allclose(r[t], expected[:3], atol=1e-12)
        np.testing.assert_allclose(o[t, :2], expected[3:5], atol=1e-12)
        np.testing.assert_allclose(np.angle(np.exp(1j * (o[t, 2] - expected[5]))), 0, atol=1e-12)
    np.testing.assert_allclose(root_rotation(o), R, atol=1e-12)


def test_root_frame_recovers_the_pose_root_and_unwraps_yaw():
    _, shape, poses = gait_joints(n_frames=200)
    poses = poses.copy()
    for dof in ("waist_flexion", "waist_bend", "waist_twist"):
        poses[:, DOF_INDEX[dof]] = 0.0  # thorax straight above the pelvis in the root frame
    poses[:, 5] = np.linspace(0.0, 4 * np.pi, 200)  # two turns: yaw must not wrap
    r, R = root_frame(forward_kinematics(poses, shape))
    o = rpy_from_rotation(R)
    np.testing.assert_allclose(r, poses[:, :3], atol=1e-12)
    np.testing.assert_allclose(o, poses[:, 3:6], atol=1e-9)
    wrapped = rpy_from_rotation(R, unwrap=False)[:, 2]
    assert np.abs(wrapped).max() <= np.pi and np.abs(np.diff(wrapped)).max() > np.pi
