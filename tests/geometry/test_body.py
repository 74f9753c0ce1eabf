"""Tests of the body model: forward kinematics, sign conventions, shapes and inverse kinematics."""

import numpy as np
import pytest

from eetrack.geometry.body import (
    DOF_INDEX,
    DOFS,
    JOINT_NAMES,
    N_DOF,
    BodyShape,
    forward_kinematics,
    pose_limits,
    rot_x,
    rot_y,
    rot_z,
)
from eetrack.geometry.body import root_rotation as root_rotation_matrix
from eetrack.geometry.kinematics import pose_from_joints, root_from_joints

J = {name: i for i, name in enumerate(JOINT_NAMES)}
LENGTH_JOINTS = {
    "hip_width": ("l_hip", "r_hip"), "torso": ("pelvis", "thorax"), "head": ("thorax", "head"),
    "l_clavicle": ("thorax", "l_shoulder"), "r_clavicle": ("thorax", "r_shoulder"),
    "l_upperarm": ("l_shoulder", "l_elbow"), "r_upperarm": ("r_shoulder", "r_elbow"),
    "l_forearm": ("l_elbow", "l_wrist"), "r_forearm": ("r_elbow", "r_wrist"),
    "l_thigh": ("l_hip", "l_knee"), "r_thigh": ("r_hip", "r_knee"),
    "l_shin": ("l_knee", "l_ankle"), "r_shin": ("r_knee", "r_ankle"),
}
#: a subject with asymmetric, non-reference lengths, so that mixed-up lengths would show
LENGTHS = {
    "hip_width": 0.22, "torso": 0.53, "head": 0.28, "l_clavicle": 0.18, "r_clavicle": 0.2,
    "l_upperarm": 0.31, "r_upperarm": 0.3, "l_forearm": 0.25, "r_forearm": 0.27,
    "l_thigh": 0.45, "r_thigh": 0.44, "l_shin": 0.41, "r_shin": 0.43,
}


def neck_rotation(pose):
    """Ry Rx Rz of the neck's angles (module docstring of eetrack.geometry.body), written out."""
    angle = {axis: sign * pose[DOF_INDEX[name]] for name, rot, axis, sign, _, _ in DOFS
             if rot == "neck"}
    return (rot_y(np.array(angle["y"])) @ rot_x(np.array(angle["x"]))
            @ rot_z(np.array(angle["z"])))


def random_poses(rng, n, tilt=np.pi / 2, margin=0.0):
    """Poses uniformly within the joint limits (shrunk by ``margin`` rad), root tilt within
    +-tilt, root position within a few metres and any heading."""
    lo, hi = pose_limits()
    lo, hi = lo + margin, hi - margin
    x = rng.uniform(np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi),
                    size=(n, N_DOF))
    x[:, :3] = rng.uniform(-2.0, 2.0, size=(n, 3))
    x[:, 3:5] = rng.uniform(-tilt, tilt, size=(n, 2))
    return x


def test_rotation_helpers_are_rotations():
    a = np.linspace(-3, 3, 7)
    for rot in (rot_x, rot_y, rot_z):
        R = rot(a)
        assert R.shape == (7, 3, 3)
        np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape),
                                   atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # right-handed: a positive rotation about z takes x to y, about x takes y to z, about y z to x
    q = np.pi / 2
    np.testing.assert_allclose(rot_z(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rot_x(q) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rot_y(q) @ [0, 0, 1], [1, 0, 0], atol=1e-12)


def test_segment_lengths_are_preserved():
    shape = BodyShape(lengths=LENGTHS)
    joints = forward_kinematics(random_poses(np.random.default_rng(0), 200), shape)
    assert joints.shape == (200, 15, 3)
    for name, (a, b) in LENGTH_JOINTS.items():
        d = np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1)
        np.testing.assert_allclose(d, LENGTHS[name], atol=1e-12, err_msg=name)


def test_rest_pose_geometry():
    """Every angle 0: standing upright at the root, facing +x, left = +y, arms and legs straight."""
    L = LENGTHS
    shape = BodyShape(lengths=L)
    root = np.array([0.3, -0.2, 1.0])
    pose = np.zeros(N_DOF)
    pose[:3] = root
    j = forward_kinematics(pose, shape) - root
    assert j.shape == (15, 3)
    np.testing.assert_allclose(j[:, 0], 0.0, atol=1e-12)  # everything in the frontal plane
    expected = {
        "pelvis": (0, 0), "thorax": (0, L["torso"]), "head": (0, L["torso"] + L["head"]),
        "l_shoulder": (L["l_clavicle"], L["torso"]),
        "l_elbow": (L["l_clavicle"], L["torso"] - L["l_upperarm"]),
        "l_wrist": (L["l_clavicle"], L["torso"] - L["l_upperarm"] - L["l_forearm"]),
        "r_shoulder": (-L["r_clavicle"], L["torso"]),
        "r_elbow": (-L["r_clavicle"], L["torso"] - L["r_upperarm"]),
        "r_wrist": (-L["r_clavicle"], L["torso"] - L["r_upperarm"] - L["r_forearm"]),
        "l_hip": (L["hip_width"] / 2, 0), "l_knee": (L["hip_width"] / 2, -L["l_thigh"]),
        "l_ankle": (L["hip_width"] / 2, -L["l_thigh"] - L["l_shin"]),
        "r_hip": (-L["hip_width"] / 2, 0), "r_knee": (-L["hip_width"] / 2, -L["r_thigh"]),
        "r_ankle": (-L["hip_width"] / 2, -L["r_thigh"] - L["r_shin"]),
    }
    for name, (y, z) in expected.items():
        np.testing.assert_allclose(j[J[name], 1:], [y, z], atol=1e-12, err_msg=name)
    # facing +x: flexing both hips by 90 degrees points the thighs along +x
    pose[DOF_INDEX["l_hip_flexion"]] = pose[DOF_INDEX["r_hip_flexion"]] = np.pi / 2
    j = forward_kinematics(pose, shape) - root
    np.testing.assert_allclose(j[J["l_knee"]], [L["l_thigh"], L["hip_width"] / 2, 0], atol=1e-12)
    np.testing.assert_allclose(j[J["r_knee"]], [L["r_thigh"], -L["hip_width"] / 2, 0], atol=1e-12)


def _towards(side, sign=1.0):
    """Unit vector away from the mid-line (+y for the left side, -y for the right) times sign."""
    return np.array([0.0, sign * (1.0 if side == "l" else -1.0), 0.0])


FORWARD, BACKWARD, UP = np.array([1.0, 0, 0]), np.array([-1.0, 0, 0]), np.array([0, 0, 1.0])
LEFT = np.array([0.0, 1.0, 0.0])


def expected_motion(name):
    """(joint that moves, expected body-frame direction, base pose entries) for a DOF.

    Axial rotations of the shoulders and hips are observed with the distal hinge flexed by
    90 degrees; a positive value is an external rotation on both sides (forearm or shin turns
    its distal end laterally for the shoulder, medially for the hip, whose shin points back).
    """
    side = name[0]
    if name == "waist_flexion":
        return "thorax", FORWARD, {}
    if name == "waist_bend":
        return "thorax", LEFT, {}
    if name == "waist_twist":  # the chest turns to the left: the right shoulder comes forward
        return "r_shoulder", FORWARD, {}
    if name == "neck_flexion":
        return "head", FORWARD, {}
    if name == "neck_bend":
        return "head", LEFT, {}
    if name == "neck_twist":
        return None, LEFT, {}  # observed on the neck rotation (the head joint is on its axis)
    if name.endswith("clavicle_elevation"):
        return f"{side}_shoulder", UP, {}
    if name.endswith("clavicle_protraction"):
        return f"{side}_shoulder", FORWARD, {}
    if name.endswith(("shoulder_flexion", "elbow_flexion")):
        return f"{side}_wrist", FORWARD, {}
    if name.endswith("hip_flexion"):
        return f"{side}_ankle", FORWARD, {}
    if name.endswith("knee_flexion"):
        return f"{side}_ankle", BACKWARD, {}
    if name.endswith(("shoulder_abduction", "elbow_carrying")):
        return f"{side}_wrist", _towards(side), {}
    if name.endswith(("hip_abduction", "knee_valgus")):
        return f"{side}_ankle", _towards(side), {}
    if name.endswith("shoulder_rotation"):
        return f"{side}_wrist", _towards(side), {f"{side}_elbow_flexion": np.pi / 2}
    if name.endswith("hip_rotation"):
        return f"{side}_ankle", _towards(side, -1.0), {f"{side}_knee_flexion": np.pi / 2}
    raise AssertionError(f"no expectation for {name}")


@pytest.mark.parametrize("dof", [d[0] for d in DOFS])
def test_sign_conventions(dof):
    """A positive angle moves the distal joint in the anatomical direction of the docstring."""
    shape = BodyShape(lengths=LENGTHS)
    joint, direction, base_entries = expected_motion(dof)
    base = np.zeros(N_DOF)
    base[:6] = [0.4, -1.2, 0.95, 0.0, 0.0, 2.1]  # somewhere in the world, heading 120 degrees
    for key, value in base_entries.items():
        base[DOF_INDEX[key]] = value
    lo, hi = pose_limits()
    i = DOF_INDEX[dof]
    angle = min(np.deg2rad(20.0), hi[i] - 1e-6)
    assert lo[i] <= base[i] < angle <= hi[i]
    moved = base.copy()
    moved[i] += angle
    world_from_body = root_rotation_matrix(base[None, 3:6])[0]
    if joint is None:  # neck twist: the forward axis of the head turns to the subject's left
        R = neck_rotation(moved)
        delta = R @ FORWARD - FORWARD
    else:
        delta_world = forward_kinematics(moved, shape)[J[joint]] - forward_kinematics(
            base, shape)[J[joint]]
        delta = world_from_body.T @ delta_world
    size = np.linalg.norm(delta)
    assert size > 0.02, f"{dof} barely moves {joint}: {size:.4f}"
    assert delta @ direction > 0.7 * size, (
        f"{dof} moves {joint} by {np.round(delta, 4)} in the body frame, expected along "
        f"{direction}")


def test_left_right_mirror_symmetry():
    """Equal left and right angles give a skeleton mirrored in the sagittal plane (y -> -y)."""
    rng = np.random.default_rng(5)
    shape = BodyShape()
    lo, hi = pose_limits()
    for _ in range(10):
        pose = np.zeros(N_DOF)
        pose[2] = 1.0
        for name, *_ in DOFS:
            if name.startswith("l_"):
                i, k = DOF_INDEX[name], DOF_INDEX["r_" + name[2:]]
                pose[i] = pose[k] = rng.uniform(lo[i], hi[i])
            elif not name.startswith("r_") and name.endswith("flexion"):
                i = DOF_INDEX[name]
                pose[i] = rng.uniform(lo[i], hi[i])
        j = forward_kinematics(pose, shape)
        mirrored = j * [1, -1, 1]
        for name in JOINT_NAMES:
            other = {"l": "r", "r": "l"}.get(name[0]) + name[1:] if name[1] == "_" else name
            np.testing.assert_allclose(mirrored[J[other]], j[J[name]], atol=1e-12,
                                       err_msg=name)


def test_batched_equals_loop():
    shape = BodyShape(lengths=LENGTHS)
    poses = random_poses(np.random.default_rng(1), 25)
    batch = forward_kinematics(poses, shape)
    for p in range(25):
        single = forward_kinematics(poses[p], shape)
        assert single.shape == (15, 3)
        np.testing.assert_allclose(batch[p], single, atol=1e-13)


def test_root_yaw_rotates_about_the_pelvis():
    shape = BodyShape(lengths=LENGTHS)
    poses = random_poses(np.random.default_rng(2), 10)
    poses[:, 3:5] = 0.0  # yaw is applied last: Rz(yaw) Ry(pitch) Rx(roll); with 0 tilt it is pure
    j0 = forward_kinematics(poses, shape)
    for yaw in (0.3, -2.0, 4.0):
        turned = poses.copy()
        turned[:, 5] += yaw
        j1 = forward_kinematics(turned, shape)
        pelvis = poses[:, None, :3]
        expected = (j0 - pelvis) @ rot_z(np.array(yaw)).T + pelvis
        np.testing.assert_allclose(j1, expected, atol=1e-12)
    # with a tilt, the yaw still rotates the whole skeleton about the vertical through the pelvis
    tilted = random_poses(np.random.default_rng(3), 10)
    j0 = forward_kinematics(tilted, shape)
    turned = tilted.copy()
    turned[:, 5] += 1.1
    pelvis = tilted[:, None, :3]
    np.testing.assert_allclose(forward_kinematics(turned, shape),
                               (j0 - pelvis) @ rot_z(np.array(1.1)).T + pelvis, atol=1e-12)


def test_root_translation_translates_everything():
    shape = BodyShape()
    poses = random_poses(np.random.default_rng(4), 5)
    moved = poses.copy()
    moved[:, :3] += [1.0, -2.0, 0.5]
    np.testing.assert_allclose(forward_kinematics(moved, shape),
                               forward_kinematics(poses, shape) + np.array([1.0, -2.0, 0.5]),
                               atol=1e-12)


def test_root_from_joints_recovers_root_of_a_straight_trunk():
    shape = BodyShape(lengths=LENGTHS)
    poses = random_poses(np.random.default_rng(6), 20, tilt=1.2)
    poses[:, 6:9] = 0.0  # waist angles 0: the thorax lies on the pelvis z axis
    for pose, joints in zip(poses, forward_kinematics(poses, shape), strict=True):
        root = root_from_joints(joints)
        np.testing.assert_allclose(root[:5], pose[:5], atol=1e-9)
        assert np.angle(np.exp(1j * (root[5] - pose[5]))) == pytest.approx(0.0, abs=1e-9)


def check_ik(pose, shape):
    joints = forward_kinematics(pose, shape)
    fit, rms = pose_from_joints(joints, shape)
    lo, hi = pose_limits()
    assert fit.shape == (N_DOF,)
    assert np.all((fit >= lo - 1e-9) & (fit <= hi + 1e-9))
    err = np.sqrt(np.mean(np.sum((forward_kinematics(fit, shape) - joints) ** 2, axis=1)))
    assert rms == pytest.approx(err, abs=1e-9)
    assert rms < 1e-3, f"IK rms {rms * 1000:.2f} mm for pose {np.round(pose, 3).tolist()}"


def test_pose_from_joints_recovers_joints():
    """IK on random everyday poses (angles ~ N(0, 20 deg) within the limits, any heading, root
    tilt up to 17 degrees) reproduces the joints to < 1 mm rms."""
    shape = BodyShape(lengths=LENGTHS)
    rng = np.random.default_rng(7)
    lo, hi = pose_limits()
    for _ in range(5):
        pose = np.clip(rng.normal(scale=0.35, size=N_DOF), lo + 1e-3, hi - 1e-3)
        pose[:3] = rng.uniform(-2.0, 2.0, size=3)
        pose[3:5] = rng.uniform(-0.3, 0.3, size=2)
        pose[5] = rng.uniform(-np.pi, np.pi)
        check_ik(pose, shape)


#: a pose within the limits (left arm raised overhead: shoulder flexion 145, abduction 153 deg)
#: on which the single-start least squares stops in a local minimum at 32 mm rms
OVERHEAD = np.array([
    -0.345, -1.482, -0.11, 0.096, -0.153, 0.065, 0.659, -0.43, 0.502, 0.467, 0.401, -0.754,
    0.438, -0.269, -0.191, 0.31, 2.536, 2.678, -0.088, -0.026, -0.584, 0.458, 1.948, 0.394, 0.763,
    -0.093, 1.174, 0.724, 0.809, -0.191, 0.189, 0.689, 1.18, 0.047, 0.068, 0.091])


@pytest.mark.xfail(strict=True, reason="pose_from_joints: local minimum for an overhead arm "
                   "(about a third of poses drawn uniformly within the limits fail)")
def test_pose_from_joints_recovers_an_overhead_arm():
    check_ik(OVERHEAD, BodyShape())


def test_pose_from_joints_rejects_bad_input():
    shape = BodyShape()
    with pytest.raises(ValueError, match=r"\(15, 3\)"):
        pose_from_joints(np.zeros((14, 3)), shape)
    joints = forward_kinematics(np.zeros(N_DOF), shape)
    joints[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        pose_from_joints(joints, shape)


def test_body_shape_from_joints_recovers_lengths():
    shape = BodyShape(lengths=LENGTHS)
    poses = random_poses(np.random.default_rng(8), 7)
    joints = forward_kinematics(poses, shape)
    for frames in (joints[0], joints):
        measured = BodyShape.from_joints(frames)
        for name, value in LENGTHS.items():
            assert measured.lengths[name] == pytest.approx(value, abs=1e-12), name
    # with non-finite frames ignored and the median taken over noisy frames
    noisy = joints + np.random.default_rng(9).normal(scale=1e-4, size=joints.shape)
    noisy[2] = np.nan
    measured = BodyShape.from_joints(noisy)
    for name, value in LENGTHS.items():
        assert measured.lengths[name] == pytest.approx(value, abs=5e-4), name


def test_body_shape_radii_scale_with_stature():
    short = BodyShape.from_joints(forward_kinematics(np.zeros(N_DOF), BodyShape()),
                                  stature_m=1.4)
    ref = BodyShape()
    for part, (r0, r1) in ref.radii.items():
        assert short.radii[part][0] == pytest.approx(r0 * 1.4 / 1.75)
        assert short.radii[part][1] == pytest.approx(r1 * 1.4 / 1.75)
    custom = BodyShape.from_joints(forward_kinematics(np.zeros(N_DOF), BodyShape()),
                                   radii={"head": (0.07, 0.1)})
    assert custom.radii["head"] == (0.07, 0.1)
    assert custom.radii_array().shape == (10, 2)
    assert custom.with_radii({"torso": (0.2, 0.2)}).radii["torso"] == (0.2, 0.2)
    # the reference subject's estimated stature is its nominal height to within 3 cm
    assert ref.stature_m == pytest.approx(1.75, abs=0.03)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"radii": {"tail": (0.1, 0.1)}}, "tail"),
        ({"radii": {"head": (0.1, -0.1)}}, "head"),
        ({"radii": {"head": (0.1,)}}, "head"),
        ({"lengths": {**LENGTHS, "torso": -0.5}}, "torso"),
        ({"lengths": {**LENGTHS, "torso": np.nan}}, "torso"),
        ({"lengths": {k: v for k, v in LENGTHS.items() if k != "l_shin"}}, "l_shin"),
        ({"lengths": {**LENGTHS, "tail": 0.5}}, "tail"),
    ],
)
def test_body_shape_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BodyShape(**kwargs)


def test_forward_kinematics_and_from_joints_reject_wrong_shapes():
    with pytest.raises(ValueError, match="36"):
        forward_kinematics(np.zeros((3, 35)), BodyShape())
    with pytest.raises(ValueError, match="15, 3"):
        BodyShape.from_joints(np.zeros((4, 14, 3)))
