"""Mocap to the 15 joints: joint maps, head top, units, axes, resampling, the shared CMU walks."""

import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES
from eetrack.mocap.bvh import read_bvh
from eetrack.mocap.joints import (
    CMU_UNIT_M,
    HEAD_TOP_LEG_RATIO,
    JointMap,
    MocapError,
    clip_from_bvh,
    detect_joint_map,
    load_mocap,
    resample,
)
from tests.mocap.test_bvh import POS, write_bvh

J = {name: i for i, name in enumerate(JOINT_NAMES)}
ROT = ("Zrotation", "Xrotation", "Yrotation")

# A standing skeleton, Y up, centimetres: (role, parent role, offset). Heights: hip joints 95,
# knees 50, ankles 8, neck base 150, skull base 160, head end site 178.
ROLES = [
    ("hips", None, (0, 0, 0)),
    ("l_upleg", "hips", (10, -5, 0)), ("l_leg", "l_upleg", (0, -45, 0)),
    ("l_foot", "l_leg", (0, -42, 0)),
    ("r_upleg", "hips", (-10, -5, 0)), ("r_leg", "r_upleg", (0, -45, 0)),
    ("r_foot", "r_leg", (0, -42, 0)),
    ("spine", "hips", (0, 10, 0)), ("spine1", "spine", (0, 20, 0)),
    ("neck", "spine1", (0, 20, 0)), ("head", "neck", (0, 10, 0)),
    ("l_clav", "spine1", (3, 18, 0)), ("l_arm", "l_clav", (15, 0, 0)),
    ("l_forearm", "l_arm", (28, 0, 0)), ("l_hand", "l_forearm", (25, 0, 0)),
    ("r_clav", "spine1", (-3, 18, 0)), ("r_arm", "r_clav", (-15, 0, 0)),
    ("r_forearm", "r_arm", (-28, 0, 0)), ("r_hand", "r_forearm", (-25, 0, 0)),
]
HEAD_END = (0, 18, 0)
LEG_CM = 87.0


def _side(left, right, names):
    return {f"{s}_{role}": f"{prefix}{name}" for role, name in names.items()
            for s, prefix in (("l", left), ("r", right))}


CMU = {"hips": "Hips", "spine": "Spine", "spine1": "Spine1", "neck": "Neck", "head": "Head",
       **_side("Left", "Right", {"upleg": "UpLeg", "leg": "Leg", "foot": "Foot",
                                 "clav": "Shoulder", "arm": "Arm", "forearm": "ForeArm",
                                 "hand": "Hand"})}
BIOVISION = {"hips": "Hips", "spine": "Chest", "spine1": "Chest2", "neck": "Neck", "head": "Head",
             **_side("Left", "Right", {"upleg": "Hip", "leg": "Knee", "foot": "Ankle",
                                       "clav": "Collar", "arm": "Shoulder", "forearm": "Elbow",
                                       "hand": "Wrist"})}
REALLUSION = {"hips": "CC_Base_Hip", "spine": "CC_Base_Waist", "spine1": "CC_Base_Spine02",
              "neck": "CC_Base_NeckTwist01", "head": "CC_Base_Head",
              **_side("CC_Base_L_", "CC_Base_R_", {"upleg": "Thigh", "leg": "Calf", "foot": "Foot",
                                                   "clav": "Clavicle", "arm": "Upperarm",
                                                   "forearm": "Forearm", "hand": "Hand"})}
MIXAMO = {role: "mixamorig1:" + name for role, name in CMU.items()}


def rest_positions_cm():
    """World positions (Y up, cm) of the roles in the rest pose, root at height 100."""
    out = {}
    for role, parent, offset in ROLES:
        out[role] = (out[parent] if parent else np.array([0.0, 100.0, 0.0])) + offset
    return out


def write_skeleton(path, names, scale=1.0, motion=None, head_end=True, head_top_joint=None,
                   frame_time=1 / 120):
    """Write the skeleton of ROLES with the given joint names; hips at (0, 100, 0) cm."""
    index = {role: i for i, (role, _, _) in enumerate(ROLES)}
    joints = [(names[role], index[parent] if parent else -1, np.multiply(offset, scale),
               (*POS, *ROT) if parent is None else ROT) for role, parent, offset in ROLES]
    end_sites = {}
    if head_top_joint:
        joints.insert(index["head"] + 1, (head_top_joint, index["head"],
                                          np.multiply(HEAD_END, scale), ()))
        joints = [(n, p + (p > index["head"]), o, c) for n, p, o, c in joints]
    elif head_end:
        end_sites[names["head"]] = np.multiply(HEAD_END, scale)
    if motion is None:
        motion = np.zeros((2, 3 + 3 * len(ROLES)))
        motion[:, 1] = 100 * scale
        motion[1, 2] = 10 * scale  # frame 1: 10 cm forward (+z)
    return write_bvh(path, joints, motion, frame_time, end_sites)


def expected_zup_m(point_cm):
    """(x, y, z) Y up in cm -> (x, -z, y) Z up in m."""
    x, y, z = point_cm
    return np.array([x, -z, y]) * 0.01


@pytest.mark.parametrize("names, convention", [
    (CMU, "cmu"), (MIXAMO, "mixamo"), (BIOVISION, "biovision"), (REALLUSION, "reallusion")])
def test_conventions_are_detected(tmp_path, names, convention):
    bvh = read_bvh(write_skeleton(tmp_path / "s.bvh", names))
    jm = detect_joint_map(bvh.names)
    assert jm.name == convention
    assert jm.joints["l_hip"] == names["l_upleg"] and jm.joints["r_wrist"] == names["r_hand"]
    assert jm.joints["l_shoulder"] == names["l_arm"] and jm.joints["thorax"] == names["neck"]
    assert jm.head_top == (f"{names['head']}_end" if convention != "reallusion" else None)


def test_no_convention_is_an_error_listing_the_joints(tmp_path):
    names = {role: f"j_{role}" for role, _, _ in ROLES}
    path = write_skeleton(tmp_path / "custom.bvh", names)
    assert detect_joint_map(read_bvh(path).names) is None
    with pytest.raises(MocapError, match=r"custom\.bvh: the joint names match no built-in"
                                         r".*j_l_leg"):
        load_mocap(path)


def test_cmu_skeleton_gives_the_15_joints_in_metres_z_up(tmp_path):
    clip = load_mocap(write_skeleton(tmp_path / "cmu.bvh", CMU))
    rest = rest_positions_cm()
    assert clip.joints.shape == (2, 15, 3) and clip.joint_names == JOINT_NAMES
    assert clip.convention == "cmu" and clip.metres_per_unit == 0.01 and clip.fps == 120.0
    roles = {"l_shoulder": "l_arm", "l_elbow": "l_forearm", "l_wrist": "l_hand",
             "r_shoulder": "r_arm", "r_elbow": "r_forearm", "r_wrist": "r_hand",
             "l_hip": "l_upleg", "l_knee": "l_leg", "l_ankle": "l_foot",
             "r_hip": "r_upleg", "r_knee": "r_leg", "r_ankle": "r_foot", "thorax": "neck"}
    for joint, role in roles.items():
        np.testing.assert_allclose(clip.joints[0, J[joint]], expected_zup_m(rest[role]),
                                   atol=1e-9, err_msg=joint)
    pelvis = 0.5 * (rest["l_upleg"] + rest["r_upleg"])
    np.testing.assert_allclose(clip.joints[0, J["pelvis"]], expected_zup_m(pelvis), atol=1e-9)
    np.testing.assert_allclose(clip.joints[0, J["head"]],
                               expected_zup_m(rest["head"] + HEAD_END), atol=1e-9)
    assert clip.joints[0, J["head"], 2] == pytest.approx(1.78)
    assert clip.mapping["head"] == "Head_end" and clip.mapping["l_knee"] == "LeftLeg"
    assert clip.mapping["pelvis"] == "midpoint(LeftUpLeg, RightUpLeg)"
    # 10 cm forward along BVH +z is 10 cm along -y in Z up
    np.testing.assert_allclose(clip.joints[1] - clip.joints[0],
                               np.broadcast_to([0, -0.1, 0], (15, 3)), atol=1e-9)
    # a proper rotation keeps the left side on the left: left = up x forward
    left = np.cross([0, 0, 1], [0, -1, 0])
    assert np.dot(clip.joints[0, J["l_hip"]] - clip.joints[0, J["r_hip"]], left) > 0


def test_mixamo_head_top_joint_and_prefix(tmp_path):
    path = write_skeleton(tmp_path / "mixamo.bvh", MIXAMO, head_top_joint="mixamorig1:HeadTop_End")
    clip = load_mocap(path)
    assert clip.convention == "mixamo" and clip.mapping["head"] == "mixamorig1:HeadTop_End"
    np.testing.assert_allclose(clip.joints[0, J["head"]],
                               expected_zup_m(rest_positions_cm()["head"] + HEAD_END), atol=1e-9)


def test_head_top_is_derived_from_the_skull_base_without_an_end_site(tmp_path):
    clip = load_mocap(write_skeleton(tmp_path / "cc.bvh", REALLUSION, head_end=False))
    assert clip.convention == "reallusion"
    rest = rest_positions_cm()
    # neck base (0, 150, 0) -> skull base (0, 160, 0): straight up by k * leg
    top = rest["head"] + [0, HEAD_TOP_LEG_RATIO * LEG_CM, 0]
    forward = np.array([0.0, 0.0, 10.0])  # frame 1: the root 10 cm along BVH +z
    expected = [expected_zup_m(top), expected_zup_m(top + forward)]
    np.testing.assert_allclose(clip.joints[:, J["head"]], expected, atol=1e-9)
    assert clip.mapping["head"].startswith("CC_Base_Head + 0.2 * leg")


@pytest.mark.parametrize("units, scale", [("m", 0.01), ("mm", 10.0), ("cmu", 0.01 / CMU_UNIT_M),
                                          ("cm", 1.0)])
def test_units_are_detected_from_the_stature(tmp_path, units, scale):
    reference = load_mocap(write_skeleton(tmp_path / "cm.bvh", CMU)).joints
    path = write_skeleton(tmp_path / f"{units}.bvh", CMU, scale=scale)
    clip = load_mocap(path)
    assert clip.metres_per_unit == pytest.approx(0.01 / scale)
    np.testing.assert_allclose(clip.joints, reference, atol=1e-5)
    np.testing.assert_allclose(load_mocap(path, units=units).joints, reference, atol=1e-5)
    np.testing.assert_allclose(load_mocap(path, units=0.01 / scale).joints, reference, atol=1e-5)


def test_bad_units_are_errors(tmp_path):
    tiny = write_skeleton(tmp_path / "tiny.bvh", CMU, scale=1e-4)  # a 1.8 cm subject in metres
    with pytest.raises(MocapError, match=r"cannot tell the units from a leg length of 0\.0087"):
        load_mocap(tiny)
    with pytest.raises(MocapError, match="unknown units 'feet'"):
        load_mocap(tiny, units="feet")
    with pytest.raises(MocapError, match="units must be positive"):
        load_mocap(tiny, units=-1.0)


def test_z_up_files_are_not_rotated(tmp_path):
    path = write_skeleton(tmp_path / "cmu.bvh", CMU)
    y_up, z_up = load_mocap(path), load_mocap(path, up_axis="z")
    np.testing.assert_allclose(z_up.joints[..., [0, 2, 1]] * [1, -1, 1], y_up.joints, atol=1e-12)
    with pytest.raises(MocapError, match="up_axis"):
        load_mocap(path, up_axis="x")


def test_floor_puts_the_lowest_ankle_at_ankle_height(tmp_path):
    clip = load_mocap(write_skeleton(tmp_path / "cmu.bvh", CMU), floor=True)
    ankles = clip.joints[:, [J["l_ankle"], J["r_ankle"]], 2]
    assert ankles.min() == pytest.approx(0.039 * LEG_CM / 100 / 0.49)


def test_user_toml_map_overrides_and_checks_names(tmp_path):
    names = {role: f"j_{role}" for role, _, _ in ROLES}
    path = write_skeleton(tmp_path / "custom.bvh", names)
    limbs = {"shoulder": "arm", "elbow": "forearm", "wrist": "hand", "hip": "upleg",
             "knee": "leg", "ankle": "foot"}
    lines = ["[joints]", 'head = "j_head"', 'pelvis = "j_hips"']
    lines += [f'{s}_{joint} = "j_{s}_{role}"' for joint, role in limbs.items() for s in "lr"]
    toml = tmp_path / "map.toml"
    toml.write_text("\n".join([*lines, "[head_top]", 'joint = "j_head_end"']) + "\n")
    clip = load_mocap(path, joint_map=toml)
    rest = rest_positions_cm()
    assert clip.convention == str(toml) and clip.mapping["pelvis"] == "j_hips"
    np.testing.assert_allclose(clip.joints[0, J["pelvis"]], expected_zup_m(rest["hips"]))
    # no thorax in the map: the midpoint of the shoulders
    assert clip.mapping["thorax"] == "midpoint(j_l_arm, j_r_arm)"
    np.testing.assert_allclose(clip.joints[0, J["thorax"]],
                               expected_zup_m(0.5 * (rest["l_arm"] + rest["r_arm"])))
    # a map replaces a detected convention; leg_ratio sets the k of the derived head top
    cmu = write_skeleton(tmp_path / "cmu.bvh", CMU)
    toml.write_text(CMU_MAP_TOML + "[head_top]\nleg_ratio = 0.1\n")
    clip = load_mocap(cmu, joint_map=toml)
    top = rest["head"] + [0, 0.1 * LEG_CM, 0]
    np.testing.assert_allclose(clip.joints[0, J["head"]], expected_zup_m(top), atol=1e-9)
    assert clip.mapping["head"].startswith("Head + 0.1 * leg")


CMU_MAP_TOML = "[joints]\n" + "".join(
    f'{joint} = "{name}"\n' for joint, name in {
        "head": "Head", "thorax": "Neck",
        **_side("Left", "Right", {"shoulder": "Arm", "elbow": "ForeArm", "wrist": "Hand",
                                  "hip": "UpLeg", "knee": "Leg", "ankle": "Foot"})}.items())


@pytest.mark.parametrize("text, problem", [
    ('[joints]\nhead = "j_head"\nl_hip = "nope"\n', r"lacks l_shoulder"),
    (CMU_MAP_TOML + '[head_top]\nleg_ratio = "big"\n', r"leg_ratio must be a number"),
    (CMU_MAP_TOML + '[head_top]\njoint = 3\n', r"joint names must be strings"),
    ('[joints]\nneck = "j_neck"\n', r"\[joints\] has unknown keys \['neck'\]"),
    ("[skeleton]\n", r"unknown tables \['skeleton'\]"),
    ("[joints\n", r"cannot read the joint map"),
])
def test_bad_joint_map_files(tmp_path, text, problem):
    toml = tmp_path / "map.toml"
    toml.write_text(text)
    path = write_skeleton(tmp_path / "cmu.bvh", CMU)
    with pytest.raises(MocapError, match=problem):
        load_mocap(path, joint_map=toml)


def test_unknown_joint_names_in_a_map_list_the_available_names(tmp_path):
    path = write_skeleton(tmp_path / "cmu.bvh", CMU)
    joints = dict(detect_joint_map(read_bvh(path).names).joints, l_knee="LeftKnee")
    with pytest.raises(MocapError, match=r"not in the file: LeftKnee\. Joints in the file: Hips, "
                                         r"LeftUpLeg, LeftLeg"):
        load_mocap(path, joint_map=JointMap("mine", joints))


def test_first_frame_and_fps(tmp_path):
    path = write_skeleton(tmp_path / "cmu.bvh", CMU)
    whole = load_mocap(path)
    np.testing.assert_array_equal(clip_from_bvh(read_bvh(path)).joints, whole.joints)
    assert load_mocap(path, first_frame=1).n_frames == 1
    np.testing.assert_allclose(load_mocap(path, first_frame=1).joints, whole.joints[1:])
    with pytest.raises(MocapError, match="first_frame 2"):
        load_mocap(path, first_frame=2)
    doubled = load_mocap(path, fps=240)
    assert doubled.fps == 240 and doubled.n_frames == 3
    np.testing.assert_allclose(doubled.joints[1], whole.joints.mean(axis=0))
    with pytest.raises(MocapError, match="unsupported motion-capture format"):
        load_mocap(tmp_path / "clip.c3d")


# ---------------------------------------------------------------------------- resampling
def test_resample_halves_120_to_60_and_keeps_common_times():
    rng = np.random.default_rng(1)
    joints = rng.normal(size=(240, 15, 3))
    half = resample(joints, 120, 60)
    assert half.shape == (120, 15, 3)
    np.testing.assert_array_equal(half, joints[::2])


def test_resample_interpolates_linear_motion_exactly():
    t = np.arange(61) / 60
    joints = np.stack([t, 2 * t, -t], axis=-1)[:, None, :] * np.ones((1, 15, 1))
    out = resample(joints, 60, 100)
    t_out = np.arange(101) / 100
    assert out.shape == (101, 15, 3)
    np.testing.assert_allclose(out[:, 3], np.stack([t_out, 2 * t_out, -t_out], -1), atol=1e-12)
    np.testing.assert_array_equal(resample(joints[:1], 60, 30), joints[:1])
    with pytest.raises(ValueError, match="frame rates must be positive"):
        resample(joints, 0, 30)


# ---------------------------------------------------------------------------- real data
SEGMENTS = [("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("r_shoulder", "r_elbow"),
            ("r_elbow", "r_wrist"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"),
            ("r_hip", "r_knee"), ("r_knee", "r_ankle"), ("l_hip", "r_hip"), ("thorax", "head")]


@pytest.fixture
def cmu_walks(shared_data):
    files = sorted((shared_data / "mocap" / "cmu-walks").glob("*.bvh"))
    if not files:
        pytest.skip(f"no BVH files in {shared_data / 'mocap' / 'cmu-walks'}")
    return files


def test_cmu_walks_have_plausible_anatomy_and_gait(cmu_walks):
    for path in cmu_walks:
        clip = load_mocap(path, first_frame=1)
        X = clip.joints
        assert clip.convention == "reallusion" and clip.metres_per_unit == 0.01, path
        assert clip.fps == 60.0 and X.shape == (clip.n_frames, 15, 3) and np.all(np.isfinite(X))
        stature = np.median(X[:, J["head"], 2])
        assert 1.4 < stature < 2.1, (path, stature)
        for a, b in SEGMENTS:
            length = np.linalg.norm(X[:, J[a]] - X[:, J[b]], axis=-1)
            assert np.ptp(length) < 0.01 and length.min() > 0.05, (path, a, b)
        np.testing.assert_allclose(X[:, J["pelvis"]], 0.5 * (X[:, J["l_hip"]] + X[:, J["r_hip"]]))
        assert np.all(X[:, J["head"], 2] > X[:, J["thorax"], 2] + 0.15), path
        assert np.all(X[:, J["thorax"], 2] > X[:, J["pelvis"], 2] + 0.3), path
        ankles = X[:, [J["l_ankle"], J["r_ankle"]], 2].min(axis=1)
        assert -0.02 < ankles.min() < 0.15, path
        travel = X[-1, J["pelvis"], :2] - X[0, J["pelvis"], :2]
        speed = np.linalg.norm(travel) / ((clip.n_frames - 1) / clip.fps)
        assert 0.5 < speed < 2.0, (path, speed)
        forward = np.append(travel / np.linalg.norm(travel), 0.0)
        left = np.cross([0, 0, 1], forward)
        assert np.mean((X[:, J["l_hip"]] - X[:, J["r_hip"]]) @ left > 0) > 0.95, path


def test_cmu_walk_resampled_to_120_and_back(cmu_walks):
    clip = load_mocap(cmu_walks[0], first_frame=1)
    fast = load_mocap(cmu_walks[0], first_frame=1, fps=120)
    assert fast.fps == 120 and fast.n_frames == 2 * clip.n_frames - 1
    np.testing.assert_allclose(fast.joints[::2], clip.joints, atol=1e-12)
    back = resample(fast.joints, 120, 60)
    assert back.shape == clip.joints.shape
    np.testing.assert_allclose(back, clip.joints, atol=1e-12)
