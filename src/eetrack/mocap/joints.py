"""Motion capture to the 15 joints of eetrack: joint-name maps, units, axes and frame rate.

A BVH skeleton (:mod:`eetrack.mocap.bvh`) is reduced to the 15 joints of docs/conventions.md, with
the HumanEva-I definitions, in metres, world Z up:

- the 12 limb joints (shoulders, elbows, wrists, hips, knees, ankles) are skeleton joints, named by
  a joint map;
- ``pelvis`` is the midpoint of the two hip joints (or a joint the user map names);
- ``thorax``, the base of the neck, is the map's neck-base joint; a map without one uses the
  midpoint of the two shoulder joints;
- ``head`` is the top of the head: the map's head-top joint where the skeleton has one (an end site
  above the head, Mixamo's ``HeadTop_End``). Otherwise it is extended from the skull-base joint
  ``h`` along the neck direction::

      head_top = h + k * leg * (h - thorax) / |h - thorax|,    k = HEAD_TOP_LEG_RATIO = 0.2

  where ``leg`` is the mean hip-knee-ankle length of the skeleton. With the anthropometric
  proportions of Drillis and Contini (hip-ankle 0.49 of the stature, skull base near mouth level,
  0.90), 0.2 leg is 0.10 of the stature. On the Reallusion skeleton of the shared CMU walks it puts
  the top of the head 11 cm above the eyes (an adult's is 11-12 cm) and gives a stature of 1.85 m,
  which the T-pose's eye, shoulder, hip and knee heights and the arm span (1.80-1.94 m) agree with.

Joint maps: built in for CMU's cgspeed BVH (``LeftUpLeg`` ...), Mixamo (``mixamorig:LeftUpLeg`` ...,
any ``mixamorigN:`` prefix), Biovision-style names (``LeftHip``/``LeftKnee``/``LeftAnkle``,
``LeftShoulder``/``LeftElbow``/``LeftWrist``) and Reallusion Character Creator (``CC_Base_*``),
detected from the names; otherwise a TOML file (it replaces the built-in map)::

    [joints]                 # required: the 12 limb joints and head (the skull base)
    l_hip = "LeftUpLeg"      # ... r_ankle, l_shoulder ... r_wrist
    head = "Head"
    thorax = "Neck"          # optional: base of the neck
    pelvis = "Hips"          # optional: default the midpoint of the hips
    [head_top]               # optional
    joint = "Head_end"       # a joint at the top of the head, or
    leg_ratio = 0.2          # k of the rule above

Units: ``"m"``, ``"cm"``, ``"mm"``, ``"cmu"`` (CMU's ASF/AMC and cgspeed BVH unit, inches / 0.45 =
0.05644 m), a number of metres per file unit, or ``"auto"``: the unit for which the stature
estimated from the leg length (leg / 0.49) falls in 0.6-2.5 m; those ranges do not overlap between
the four units. Axes: BVH is Y up; ``up_axis="y"`` maps it to Z up by the proper rotation of +90
degrees about x, ``(x, y, z) -> (x, -z, y)`` (the height becomes z, x stays).
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.plausibility import STATURE_RANGE_M
from eetrack.io.plausibility import UNITS_M as SEQUENCE_UNITS_M
from eetrack.mocap.bvh import Bvh, read_bvh

__all__ = [
    "CMU_UNIT_M",
    "HEAD_TOP_LEG_RATIO",
    "JOINT_MAPS",
    "MOCAP_UNITS_M",
    "Z_UP_FROM_Y_UP",
    "JointMap",
    "MocapClip",
    "MocapError",
    "clip_from_bvh",
    "detect_joint_map",
    "load_mocap",
    "read_joint_map",
    "resample",
    "split_at_jumps",
]

#: Joint speed above which two consecutive mocap frames are taken as a discontinuity (m/s).
MAX_JOINT_SPEED_M_S = 25.0

#: The CMU mocap length unit in metres: ASF ``length 0.45`` means file value = inches * 0.45.
CMU_UNIT_M = 0.0254 / 0.45
#: Metres per file unit for the named units of a mocap file: a sequence's
#: (:data:`eetrack.io.plausibility.UNITS_M`) and CMU's.
MOCAP_UNITS_M: dict[str, float] = {**SEQUENCE_UNITS_M, "cmu": CMU_UNIT_M}
#: Head top above the skull-base joint, in leg lengths (hip to ankle), where a skeleton has no top.
HEAD_TOP_LEG_RATIO = 0.2
#: Leg length (hip to ankle joint) over stature (Drillis and Contini), for the unit guess.
LEG_STATURE_RATIO = 0.49
#: Ankle joint height over stature, for ``floor=True``.
ANKLE_STATURE_RATIO = 0.039
#: The rotation taking Y-up coordinates to Z-up ones: (x, y, z) -> (x, -z, y).
Z_UP_FROM_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

_LIMBS = ("l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
          "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle")
REQUIRED = (*_LIMBS, "head")
OPTIONAL = ("pelvis", "thorax")


class MocapError(ValueError):
    """Motion capture that cannot be mapped to the 15 joints; the message names the file."""


@dataclass(frozen=True)
class JointMap:
    """Which skeleton joints give the 15 joints.

    Attributes
    ----------
    name : str
        The convention (``"cmu"``, ``"mixamo"``, ``"biovision"``, ``"reallusion"``) or TOML file.
    joints : Mapping of str to str
        Joint name (of :data:`REQUIRED`, optionally of :data:`OPTIONAL`) -> skeleton joint name;
        ``head`` is the skull-base (or head) joint.
    head_top : str or None
        A skeleton joint at the top of the head; None derives it (see the module docstring).
    head_top_leg_ratio : float
        k of the head-top rule, in leg lengths.
    """

    name: str
    joints: Mapping[str, str]
    head_top: str | None = None
    head_top_leg_ratio: float = HEAD_TOP_LEG_RATIO

    def source_names(self) -> list[str]:
        """Every skeleton joint name the map uses."""
        return [*self.joints.values(), *([self.head_top] if self.head_top else [])]


def _side_patterns(left: str, right: str, names: dict[str, str]) -> dict[str, str]:
    """``{"l_hip": left + "UpLeg", ...}`` from ``{"hip": "UpLeg", ...}``."""
    return {f"{s}_{joint}": f"{prefix}{name}" for joint, name in names.items()
            for s, prefix in (("l", left), ("r", right))}


_CMU_LIMBS = {"shoulder": "Arm", "elbow": "ForeArm", "wrist": "Hand",
              "hip": "UpLeg", "knee": "Leg", "ankle": "Foot"}
_MIXAMO = r"mixamorig\d*[:_]"
#: Built-in conventions: joint -> regular expression a skeleton joint name must match in full.
#: ``head_top`` lists patterns tried in order; a convention without one derives the head top.
JOINT_MAPS: dict[str, dict[str, object]] = {
    "mixamo": {
        "joints": {**_side_patterns(_MIXAMO + "Left", _MIXAMO + "Right", _CMU_LIMBS),
                   "thorax": _MIXAMO + "Neck", "head": _MIXAMO + "Head"},
        "head_top": (_MIXAMO + "HeadTop_End", _MIXAMO + "Head_end"),
    },
    "cmu": {
        "joints": {**_side_patterns("Left", "Right", _CMU_LIMBS), "thorax": "Neck", "head": "Head"},
        "head_top": ("Head_end", "HeadTop_End"),
    },
    "biovision": {
        "joints": {**_side_patterns("Left", "Right", {
            "shoulder": "Shoulder", "elbow": "Elbow", "wrist": "Wrist",
            "hip": "Hip", "knee": "Knee", "ankle": "Ankle"}), "thorax": "Neck", "head": "Head"},
        "head_top": ("Head_end",),
    },
    "reallusion": {
        "joints": {**_side_patterns("CC_Base_L_", "CC_Base_R_", {
            "shoulder": "Upperarm", "elbow": "Forearm", "wrist": "Hand",
            "hip": "Thigh", "knee": "Calf", "ankle": "Foot"}),
            "thorax": "CC_Base_NeckTwist01", "head": "CC_Base_Head"},
        "head_top": (),
    },
}


def _first_match(pattern: str, names) -> str | None:
    regex = re.compile(pattern)
    return next((name for name in names if regex.fullmatch(name)), None)


def detect_joint_map(names) -> JointMap | None:
    """The first built-in convention of :data:`JOINT_MAPS` whose joints all are in ``names``.

    Parameters
    ----------
    names : sequence of str
        The skeleton's joint names.

    Returns
    -------
    JointMap or None
        The map with the skeleton's actual names; None if no convention fits.
    """
    for convention, spec in JOINT_MAPS.items():
        joints = {joint: _first_match(pattern, names) for joint, pattern in spec["joints"].items()}
        if any(name is None for name in joints.values()):
            continue
        tops = (_first_match(p, names) for p in spec["head_top"])
        return JointMap(convention, joints, next((t for t in tops if t is not None), None))
    return None


def read_joint_map(path) -> JointMap:
    """Read a joint map from a TOML file (format in the module docstring).

    Raises
    ------
    MocapError
        If the file is not TOML, has unknown tables or keys, lacks a required joint, or a value is
        not of the right type.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise MocapError(f"{path}: cannot read the joint map: {err}") from None
    unknown = set(data) - {"joints", "head_top"}
    if unknown:
        raise MocapError(f"{path}: unknown tables {sorted(unknown)} (expected joints, head_top)")
    joints = data.get("joints", {})
    head_top = data.get("head_top", {})
    checks = (("joints", joints, set(REQUIRED + OPTIONAL)), ("head_top", head_top,
                                                              {"joint", "leg_ratio"}))
    for table, values, allowed in checks:
        if not isinstance(values, dict) or set(values) - allowed:
            raise MocapError(f"{path}: [{table}] has unknown keys "
                             f"{sorted(set(values) - allowed)}; allowed: {sorted(allowed)}")
    missing = [joint for joint in REQUIRED if joint not in joints]
    if missing:
        raise MocapError(f"{path}: [joints] lacks {', '.join(missing)}")
    if not all(isinstance(v, str) for v in joints.values()) or not isinstance(
            head_top.get("joint", ""), str):
        raise MocapError(f"{path}: joint names must be strings")
    ratio = head_top.get("leg_ratio", HEAD_TOP_LEG_RATIO)
    if not isinstance(ratio, int | float) or isinstance(ratio, bool) or ratio < 0:
        raise MocapError(f"{path}: [head_top] leg_ratio must be a number >= 0, not {ratio!r}")
    return JointMap(str(path), joints, head_top.get("joint"), float(ratio))


def _joint_map(joint_map, bvh: Bvh) -> JointMap:
    if joint_map is None:
        found = detect_joint_map(bvh.names)
        if found is None:
            raise MocapError(f"{bvh.path}: the joint names match no built-in convention "
                             f"({', '.join(JOINT_MAPS)}); give a joint map TOML file. Joints: "
                             f"{', '.join(bvh.names)}")
        return found
    if isinstance(joint_map, JointMap):
        found = joint_map
    else:
        found = read_joint_map(joint_map)
    unknown = [name for name in found.source_names() if name not in bvh.names]
    if unknown:
        raise MocapError(f"{bvh.path}: joint map {found.name} names joints that are not in the "
                         f"file: {', '.join(unknown)}. Joints in the file: {', '.join(bvh.names)}")
    return found


# ---------------------------------------------------------------------------- units, axes, time
def _metres_per_unit(units, leg: float, source) -> float:
    if not isinstance(units, str):
        if not units > 0:
            raise MocapError(f"{source}: units must be positive metres per file unit, not {units}")
        return float(units)
    if units == "auto":
        fits = [u for u, m in MOCAP_UNITS_M.items()
                if STATURE_RANGE_M[0] <= leg * m / LEG_STATURE_RATIO <= STATURE_RANGE_M[1]]
        if len(fits) != 1:
            raise MocapError(f"{source}: cannot tell the units from a leg length of {leg:g} file "
                             "units; pass units= one of " + ", ".join(MOCAP_UNITS_M))
        return MOCAP_UNITS_M[fits[0]]
    if units not in MOCAP_UNITS_M:
        raise MocapError(f"{source}: unknown units {units!r}; use auto, "
                         f"{', '.join(MOCAP_UNITS_M)} or metres per unit")
    return MOCAP_UNITS_M[units]


def resample(joints: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """Resample a trajectory to another frame rate by linear interpolation.

    Output frame i is at time ``i / dst_fps``; the output covers the input's duration
    (``floor((T - 1) * dst_fps / src_fps) + 1`` frames). Frames at common times are copied exactly.

    Parameters
    ----------
    joints : ndarray of shape (T, ...)
        Frames on the first axis, e.g. (T, 15, 3).
    src_fps, dst_fps : float
        Frame rates of the input and of the output.

    Returns
    -------
    ndarray of shape (T2, ...)
    """
    joints = np.asarray(joints, dtype=float)
    if not (src_fps > 0 and dst_fps > 0):
        raise ValueError(f"frame rates must be positive, got {src_fps} and {dst_fps}")
    T = joints.shape[0]
    if T < 2:
        return joints.copy()
    n_out = int(np.floor((T - 1) * dst_fps / src_fps + 1e-9)) + 1
    u = np.arange(n_out) * (src_fps / dst_fps)  # output times in input frames
    i0 = np.minimum(np.floor(u + 1e-9).astype(np.int64), T - 2)
    f = np.clip(u - i0, 0.0, 1.0).reshape(-1, *([1] * (joints.ndim - 1)))
    return (1.0 - f) * joints[i0] + f * joints[i0 + 1]


# ---------------------------------------------------------------------------- clips
@dataclass(frozen=True, eq=False)
class MocapClip:
    """Motion capture as the 15 joints of docs/conventions.md.

    Attributes
    ----------
    joints : ndarray of shape (T, 15, 3)
        Joint positions in metres, world Z up, in the order of ``joint_names``.
    fps : float
        Frames per second.
    source : Path or None
        The file it was read from.
    joint_names : tuple of str
        :data:`eetrack.geometry.body.JOINT_NAMES`.
    mapping : dict of str to str
        How each of the 15 joints was obtained from the skeleton, e.g. ``"CC_Base_L_Thigh"``,
        ``"midpoint(LeftUpLeg, RightUpLeg)"``.
    convention : str
        The joint map used (a built-in convention name or a TOML path).
    metres_per_unit : float
        The unit scale applied.
    """

    joints: np.ndarray
    fps: float
    source: Path | None
    joint_names: tuple[str, ...] = JOINT_NAMES
    mapping: dict[str, str] = field(default_factory=dict)
    convention: str = ""
    metres_per_unit: float = 1.0

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return self.joints.shape[0]


def _unit(v: np.ndarray, source, what: str) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(norm < 1e-9):
        raise MocapError(f"{source}: {what} has zero length in some frames")
    return v / norm


def clip_from_bvh(bvh: Bvh, joint_map=None, units="auto", fps: float | None = None,
                  up_axis: str = "y", floor: bool = False, first_frame: int = 0) -> MocapClip:
    """Reduce a BVH to the 15 joints, in metres and Z up (rules in the module docstring).

    Parameters
    ----------
    bvh : Bvh
    joint_map : JointMap, str or Path, optional
        A map, or a TOML file of one; by default the built-in convention the names fit.
    units : {"auto", "m", "cm", "mm", "cmu"} or float
        The file's length unit, or metres per file unit.
    fps : float, optional
        Resample to this frame rate; by default keep the file's (its ``Frame Time`` rounded to
        0.01 fps: 0.016667 s -> 60 fps).
    up_axis : {"y", "z"}
        The file's up axis.
    floor : bool
        Shift vertically so that the lowest ankle of the clip is at the ankle height of a standing
        subject (0.039 of the stature); by default keep the file's ground.
    first_frame : int
        Drop the frames before this one (some of the shared CMU files begin with a T-pose).

    Returns
    -------
    MocapClip
    """
    source = bvh.path
    if up_axis not in ("y", "z"):
        raise MocapError(f"{source}: up_axis must be 'y' or 'z', not {up_axis!r}")
    if not 0 <= first_frame < bvh.n_frames:
        raise MocapError(f"{source}: first_frame {first_frame} but the file has {bvh.n_frames} "
                         "frames")
    jm = _joint_map(joint_map, bvh)
    X = bvh.world_positions(slice(first_frame, None))
    at = {joint: X[:, bvh.index(name)] for joint, name in jm.joints.items()}
    mapping = dict(jm.joints)
    leg = float(np.mean([np.median(np.linalg.norm(at[f"{s}_hip"] - at[f"{s}_knee"], axis=-1)
                                   + np.linalg.norm(at[f"{s}_knee"] - at[f"{s}_ankle"], axis=-1))
                         for s in "lr"]))
    scale = _metres_per_unit(units, leg, source)
    if "pelvis" not in at:
        at["pelvis"] = 0.5 * (at["l_hip"] + at["r_hip"])
        mapping["pelvis"] = f"midpoint({jm.joints['l_hip']}, {jm.joints['r_hip']})"
    if "thorax" not in at:
        at["thorax"] = 0.5 * (at["l_shoulder"] + at["r_shoulder"])
        mapping["thorax"] = f"midpoint({jm.joints['l_shoulder']}, {jm.joints['r_shoulder']})"
    if jm.head_top is not None:
        at["head"] = X[:, bvh.index(jm.head_top)]
        mapping["head"] = jm.head_top
    else:
        k_leg = jm.head_top_leg_ratio * leg
        at["head"] = at["head"] + k_leg * _unit(at["head"] - at["thorax"], source, "the neck")
        mapping["head"] = (f"{jm.joints['head']} + {jm.head_top_leg_ratio:g} * leg ({leg:.4g}) * "
                           f"unit({jm.joints['head']} - thorax)")
    joints = np.stack([at[name] for name in JOINT_NAMES], axis=1) * scale
    if up_axis == "y":
        joints = joints @ Z_UP_FROM_Y_UP.T
    if floor:
        ankles = joints[:, [JOINT_NAMES.index("l_ankle"), JOINT_NAMES.index("r_ankle")], 2]
        stature = leg * scale / LEG_STATURE_RATIO
        joints[..., 2] += ANKLE_STATURE_RATIO * stature - ankles.min()
    src_fps = round(bvh.fps, 2)
    if fps is not None and fps != src_fps:
        joints = resample(joints, src_fps, fps)
    return MocapClip(joints, float(fps or src_fps), source, JOINT_NAMES,
                     {name: mapping[name] for name in JOINT_NAMES}, jm.name, scale)


def load_mocap(path, joint_map=None, units="auto", fps: float | None = None, up_axis: str = "y",
               floor: bool = False, first_frame: int = 0) -> MocapClip:
    """Read a BVH file as the 15 joints in metres, Z up.

    Parameters
    ----------
    path : str or Path
        A ``.bvh`` file.
    joint_map, units, fps, up_axis, floor, first_frame
        As for :func:`clip_from_bvh`.

    Returns
    -------
    MocapClip

    Raises
    ------
    BvhError
        If the file is not valid BVH.
    MocapError
        If its joints cannot be mapped or its units guessed.
    """
    path = Path(path)
    if path.suffix.lower() != ".bvh":
        raise MocapError(f"{path}: unsupported motion-capture format {path.suffix!r} (use .bvh)")
    return clip_from_bvh(read_bvh(path), joint_map, units, fps, up_axis, floor, first_frame)


def split_at_jumps(joints: np.ndarray, fps: float, max_speed_m_s: float = MAX_JOINT_SPEED_M_S
                   ) -> list[np.ndarray]:
    """Cut a clip where some joint moves faster than ``max_speed_m_s`` between two frames.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
    fps : float
    max_speed_m_s : float

    Returns
    -------
    list of ndarray of shape (T_i, 15, 3)
        The pieces with at least 2 frames, in order.
    """
    step = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=1)
    pieces = np.split(joints, np.flatnonzero(step > max_speed_m_s / fps) + 1)
    return [p for p in pieces if p.shape[0] >= 2]
