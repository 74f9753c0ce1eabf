"""The articulated body: 15 joints, 10 truncated cones, a 36-DOF pose and batched kinematics.

The pose of the paper (section 3.1) is ``x = (r, o, theta)``: root position ``r`` (metres, the
pelvis), root orientation ``o`` (radians) and 30 joint angles ``theta``. eetrack lays it out as a
vector of length 36 with the particles on the first axis, ``x : ndarray of shape (P, 36)``:

======  =======================  ===============================================================
index   name                     meaning
======  =======================  ===============================================================
0-2     root_x, root_y, root_z   pelvis position in the world (metres)
3-5     root_roll, root_pitch,   root orientation ``R_root = Rz(yaw) Ry(pitch) Rx(roll)``;
        root_yaw                 yaw is the heading about world Z and is unbounded
6-35    joint angles             see :data:`DOFS` (name, joint, axis, sign, limits in degrees)
======  =======================  ===============================================================

Body frame (every joint angle 0): the subject stands upright facing +x, +y is the subject's left,
+z is up; arms hang along the sides, legs are straight. Each joint rotation is the product
``Ry(.) Rx(.) Rz(.)`` of its angles (the rotation about the segment's long axis innermost), every
angle entering with a sign chosen so that the anatomical direction is positive (flexion brings the
limb forward, except knee flexion which bends the shin backwards; abduction moves the limb away
from the mid-line; positive lateral bends and twists go to the subject's left).

The 30 angles: waist 3 (torso relative to pelvis), neck 3, clavicles 2 + 2 (elevation and
protraction move the shoulder joint on the torso), shoulders 3 + 3, elbows 2 + 2 (flexion and a
carrying angle), hips 3 + 3, knees 2 + 2 (flexion and a small valgus). The neck twist and the
shoulder/hip axial rotations only change the model through the segments below them (the cones are
circular), which is why twists are limited to anatomical ranges.

Skeleton (docs/conventions.md joint order)::

    pelvis -- thorax -- head            pelvis -- l_hip -- l_knee -- l_ankle
    thorax -- l_shoulder -- l_elbow -- l_wrist      (and the same on the right)

The 10 body parts are truncated cones between two joints (:data:`PARTS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit, prange

from eetrack.fixed_order import matmul3
from eetrack.threads import parallel_chunks

__all__ = [
    "DOFS",
    "JOINT_NAMES",
    "LENGTH_JOINTS",
    "N_DOF",
    "PARTS",
    "PART_NAMES",
    "BodyShape",
    "forward_kinematics",
    "pose_limits",
    "rot_x",
    "rot_y",
    "rot_z",
]

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "thorax", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle", "head",
)
J = {name: i for i, name in enumerate(JOINT_NAMES)}

#: (part name, proximal joint, distal joint)
PARTS: tuple[tuple[str, str, str], ...] = (
    ("torso", "pelvis", "thorax"),
    ("head", "thorax", "head"),
    ("l_upperarm", "l_shoulder", "l_elbow"),
    ("l_forearm", "l_elbow", "l_wrist"),
    ("r_upperarm", "r_shoulder", "r_elbow"),
    ("r_forearm", "r_elbow", "r_wrist"),
    ("l_thigh", "l_hip", "l_knee"),
    ("l_shin", "l_knee", "l_ankle"),
    ("r_thigh", "r_hip", "r_knee"),
    ("r_shin", "r_knee", "r_ankle"),
)
PART_NAMES: tuple[str, ...] = tuple(p[0] for p in PARTS)
#: (S, 2) joint indices of the proximal and distal end of every part
PART_JOINTS = np.array([[J[a], J[b]] for _, a, b in PARTS], dtype=np.int64)

#: Joint angles: (name, rotation, axis, sign, lower limit deg, upper limit deg).
#: ``rotation`` names the joint rotation the angle belongs to.
DOFS: tuple[tuple[str, str, str, float, float, float], ...] = (
    ("waist_flexion", "waist", "y", +1, -30, 60),
    ("waist_bend", "waist", "x", -1, -35, 35),
    ("waist_twist", "waist", "z", +1, -45, 45),
    ("neck_flexion", "neck", "y", +1, -45, 60),
    ("neck_bend", "neck", "x", -1, -40, 40),
    ("neck_twist", "neck", "z", +1, -70, 70),
    ("l_clavicle_elevation", "l_clavicle", "x", +1, -15, 35),
    ("l_clavicle_protraction", "l_clavicle", "z", -1, -25, 25),
    ("r_clavicle_elevation", "r_clavicle", "x", -1, -15, 35),
    ("r_clavicle_protraction", "r_clavicle", "z", +1, -25, 25),
    ("l_shoulder_flexion", "l_shoulder", "y", -1, -70, 180),
    ("l_shoulder_abduction", "l_shoulder", "x", +1, -35, 180),
    ("l_shoulder_rotation", "l_shoulder", "z", +1, -90, 90),
    ("r_shoulder_flexion", "r_shoulder", "y", -1, -70, 180),
    ("r_shoulder_abduction", "r_shoulder", "x", -1, -35, 180),
    ("r_shoulder_rotation", "r_shoulder", "z", -1, -90, 90),
    ("l_elbow_flexion", "l_elbow", "y", -1, 0, 155),
    ("l_elbow_carrying", "l_elbow", "x", +1, -15, 30),
    ("r_elbow_flexion", "r_elbow", "y", -1, 0, 155),
    ("r_elbow_carrying", "r_elbow", "x", -1, -15, 30),
    ("l_hip_flexion", "l_hip", "y", -1, -35, 125),
    ("l_hip_abduction", "l_hip", "x", +1, -35, 60),
    ("l_hip_rotation", "l_hip", "z", +1, -50, 50),
    ("r_hip_flexion", "r_hip", "y", -1, -35, 125),
    ("r_hip_abduction", "r_hip", "x", -1, -35, 60),
    ("r_hip_rotation", "r_hip", "z", -1, -50, 50),
    ("l_knee_flexion", "l_knee", "y", +1, 0, 160),
    ("l_knee_valgus", "l_knee", "x", +1, -15, 15),
    ("r_knee_flexion", "r_knee", "y", +1, 0, 160),
    ("r_knee_valgus", "r_knee", "x", -1, -15, 15),
)
N_ROOT = 6
N_DOF = N_ROOT + len(DOFS)
ROOT_NAMES = ("root_x", "root_y", "root_z", "root_roll", "root_pitch", "root_yaw")
DOF_NAMES: tuple[str, ...] = ROOT_NAMES + tuple(d[0] for d in DOFS)
DOF_INDEX = {name: i for i, name in enumerate(DOF_NAMES)}


def pose_limits() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limits of the 36 pose entries (radians; +-inf where unbounded).

    Returns
    -------
    lower, upper : ndarray of shape (36,)
    """
    lo = np.full(N_DOF, -np.inf)
    hi = np.full(N_DOF, np.inf)
    lo[3:5], hi[3:5] = -np.pi / 2, np.pi / 2  # roll and pitch of the root
    for i, (_, _, _, _, a, b) in enumerate(DOFS):
        lo[N_ROOT + i], hi[N_ROOT + i] = np.deg2rad(a), np.deg2rad(b)
    return lo, hi


# ---------------------------------------------------------------------------- rotations
def rot_x(a: np.ndarray) -> np.ndarray:
    """Rotations about x by angles ``a`` of shape (...,) -> (..., 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(*np.shape(a), 3, 3)


def rot_y(a: np.ndarray) -> np.ndarray:
    """Rotations about y by angles ``a`` of shape (...,) -> (..., 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(*np.shape(a), 3, 3)


def rot_z(a: np.ndarray) -> np.ndarray:
    """Rotations about z by angles ``a`` of shape (...,) -> (..., 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(*np.shape(a), 3, 3)


def root_rotation(orientation: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for root orientations of shape (P, 3) -> (P, 3, 3)."""
    return matmul3(matmul3(rot_z(orientation[:, 2]), rot_y(orientation[:, 1])),
                   rot_x(orientation[:, 0]))


# ---------------------------------------------------------------------------- body shape
#: Anthropometric cone radii (proximal, distal) in metres for a 1.75 m subject, per part.
REFERENCE_STATURE_M = 1.75
REFERENCE_RADII_M: dict[str, tuple[float, float]] = {
    "torso": (0.135, 0.145),
    "head": (0.065, 0.095),
    "upperarm": (0.05, 0.04),
    "forearm": (0.04, 0.03),
    "thigh": (0.08, 0.055),
    "shin": (0.052, 0.04),
}
#: Segment lengths of a 1.75 m subject (metres), used when no measured pose is available.
REFERENCE_LENGTHS_M: dict[str, float] = {
    "hip_width": 0.20, "torso": 0.50, "head": 0.30, "l_clavicle": 0.19, "r_clavicle": 0.19,
    "l_upperarm": 0.29, "r_upperarm": 0.29, "l_forearm": 0.26, "r_forearm": 0.26,
    "l_thigh": 0.43, "r_thigh": 0.43, "l_shin": 0.42, "r_shin": 0.42,
}
LENGTH_NAMES = tuple(REFERENCE_LENGTHS_M)
#: joint pairs whose distance defines each length
LENGTH_JOINTS = {
    "hip_width": ("l_hip", "r_hip"), "torso": ("pelvis", "thorax"), "head": ("thorax", "head"),
    "l_clavicle": ("thorax", "l_shoulder"), "r_clavicle": ("thorax", "r_shoulder"),
    "l_upperarm": ("l_shoulder", "l_elbow"), "r_upperarm": ("r_shoulder", "r_elbow"),
    "l_forearm": ("l_elbow", "l_wrist"), "r_forearm": ("r_elbow", "r_wrist"),
    "l_thigh": ("l_hip", "l_knee"), "r_thigh": ("r_hip", "r_knee"),
    "l_shin": ("l_knee", "l_ankle"), "r_shin": ("r_knee", "r_ankle"),
}


def _part_kind(part: str) -> str:
    return part[2:] if part[:2] in ("l_", "r_") else part


@dataclass(frozen=True)
class BodyShape:
    """Segment lengths and cone radii of one subject.

    Parameters
    ----------
    lengths : dict of str to float
        Metres, keys :data:`LENGTH_NAMES` (``hip_width`` is the distance between the hip joints,
        ``l_clavicle`` the distance thorax -> left shoulder, and so on).
    radii : dict of str to (float, float)
        Proximal and distal radius (metres) of every part in :data:`PART_NAMES`.
    """

    lengths: dict[str, float] = field(default_factory=lambda: dict(REFERENCE_LENGTHS_M))
    radii: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self):
        missing = set(LENGTH_NAMES) - set(self.lengths)
        if missing:
            raise ValueError(f"body shape lacks lengths {sorted(missing)}")
        unknown = set(self.lengths) - set(LENGTH_NAMES)
        if unknown:
            raise ValueError(f"unknown body lengths {sorted(unknown)}; known: {LENGTH_NAMES}")
        bad = {k: v for k, v in self.lengths.items() if not (np.isfinite(v) and v > 0)}
        if bad:
            raise ValueError(f"body lengths must be positive and finite, got {bad}")
        radii = {p: tuple(float(r) for r in self.radii[p]) if p in self.radii else
                 _scaled_radius(p, 1.0) for p in PART_NAMES}
        unknown = set(self.radii) - set(PART_NAMES)
        if unknown:
            raise ValueError(f"unknown body parts in radii {sorted(unknown)}; known: {PART_NAMES}")
        for p, r in radii.items():
            if len(r) != 2 or not all(np.isfinite(v) and v > 0 for v in r):
                raise ValueError(f"radii of {p} must be two positive numbers, got {r}")
        object.__setattr__(self, "radii", radii)

    @property
    def stature_m(self) -> float:
        """Approximate standing height: ankle-to-head-top chain plus an ankle height of 4.5%."""
        L = self.lengths
        leg = 0.5 * (L["l_thigh"] + L["r_thigh"] + L["l_shin"] + L["r_shin"])
        return (leg + L["torso"] + L["head"]) / 0.955

    def radii_array(self) -> np.ndarray:
        """Cone radii in part order, ndarray of shape (S, 2)."""
        return np.array([self.radii[p] for p in PART_NAMES])

    def with_radii(self, radii: dict[str, tuple[float, float]]) -> BodyShape:
        """A copy with some radii replaced."""
        return replace(self, radii={**self.radii, **radii})

    @classmethod
    def from_joints(cls, joints: np.ndarray, stature_m: float | None = None,
                    radii: dict[str, tuple[float, float]] | None = None) -> BodyShape:
        """Lengths measured on a 15-joint pose, radii anthropometric and scaled by stature.

        Parameters
        ----------
        joints : ndarray of shape (15, 3) or (T, 15, 3)
            Joint positions in metres (docs/conventions.md order); with several frames the median
            length over the frames is used.
        stature_m : float, optional
            Subject height; estimated from the lengths when omitted.
        radii : dict, optional
            Radii overriding the anthropometric ones.
        """
        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim == 2:
            joints = joints[None]
        if joints.shape[1:] != (15, 3):
            raise ValueError(f"joints must have shape (T, 15, 3), got {joints.shape}")
        lengths = {}
        for name, (a, b) in LENGTH_JOINTS.items():
            d = np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1)
            d = d[np.isfinite(d)]
            if d.size == 0:
                raise ValueError(f"cannot measure {name}: joints {a}/{b} are not finite")
            lengths[name] = float(np.median(d))
        shape = cls(lengths=lengths)
        scale = (stature_m or shape.stature_m) / REFERENCE_STATURE_M
        scaled = {p: _scaled_radius(p, scale) for p in PART_NAMES}
        return cls(lengths=lengths, radii={**scaled, **(radii or {})})


def _scaled_radius(part: str, scale: float) -> tuple[float, float]:
    r0, r1 = REFERENCE_RADII_M[_part_kind(part)]
    return (r0 * scale, r1 * scale)


# ---------------------------------------------------------------------------- kinematics
#: the joint rotations, in the order of the kernel's table
_ROTATIONS = ("waist", "neck", "l_clavicle", "r_clavicle", "l_shoulder", "r_shoulder",
              "l_elbow", "r_elbow", "l_hip", "r_hip", "l_knee", "r_knee")
_AXES = "yxz"  # R = Ry Rx Rz, long-axis rotation innermost
#: segment lengths in the order the kernel reads them
_LENGTH_ORDER = ("torso", "head", "l_clavicle", "r_clavicle", "l_upperarm", "r_upperarm",
                 "l_forearm", "r_forearm", "hip_width", "l_thigh", "r_thigh", "l_shin", "r_shin")


def _rotation_table() -> tuple[np.ndarray, np.ndarray]:
    """(12, 3) pose column (-1: none) and sign of every rotation's y, x and z angle."""
    column = np.full((len(_ROTATIONS), 3), -1, dtype=np.int64)
    sign = np.zeros((len(_ROTATIONS), 3))
    for i, (_, rot, axis, sgn, _, _) in enumerate(DOFS):
        r, a = _ROTATIONS.index(rot), _AXES.index(axis)
        column[r, a], sign[r, a] = N_ROOT + i, sgn
    return column, sign


_ROTATION_COLUMN, _ROTATION_SIGN = _rotation_table()
#: fewer poses than this are computed in the calling thread (a parallel launch costs more)
PARALLEL_MIN_POSES = 256


@njit(cache=True, nogil=True)
def _mul3(a, b, out):
    """``out = a @ b`` of 3x3 matrices, summed in the order of :func:`matmul3`."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True, nogil=True)
def _axis_rotation(axis, angle, out):
    """Rotation about y (0), x (1) or z (2): the matrices of :func:`rot_y`, ``rot_x``, ``rot_z``."""
    c, s = np.cos(angle), np.sin(angle)
    out[:] = 0.0
    if axis == 0:
        out[0, 0], out[0, 2], out[1, 1], out[2, 0], out[2, 2] = c, s, 1.0, -s, c
    elif axis == 1:
        out[0, 0], out[1, 1], out[1, 2], out[2, 1], out[2, 2] = 1.0, c, -s, s, c
    else:
        out[0, 0], out[0, 1], out[1, 0], out[1, 1], out[2, 2] = c, -s, s, c, 1.0


@njit(cache=True, nogil=True)
def _offset(base, R, vx, vy, vz, out, joint):
    """``out[joint] = base + R @ (vx, vy, vz)``, the product summed left to right."""
    for i in range(3):
        out[joint, i] = base[i] + (R[i, 0] * vx + R[i, 1] * vy + R[i, 2] * vz)


@njit(cache=True, nogil=True, parallel=True)
def _fk_parallel(pose, column, sign, L, out, n_chunks):
    """:func:`_fk_kernel` of ``n_chunks`` chunks of the poses in numba's threads (the same bits)."""
    P = pose.shape[0]
    for chunk in prange(n_chunks):
        _fk_kernel(pose, column, sign, L, out, chunk * P // n_chunks, (chunk + 1) * P // n_chunks)


@njit(cache=True, nogil=True)
def _fk_kernel(pose, column, sign, L, out, first, stop):
    """Joints ``out[p]`` of the poses ``p`` in ``[first, stop)``."""
    n_rot = column.shape[0]
    rot = np.empty((n_rot, 3, 3))
    R, A, T = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    R_root, R_torso, R_limb = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    eye = np.eye(3)
    for p in range(first, stop):
        for r in range(n_rot):  # R = I Ry Rx Rz with the angles the joint has
            R[:] = eye
            for a in range(3):
                if column[r, a] >= 0:
                    _axis_rotation(a, sign[r, a] * pose[p, column[r, a]], A)
                    _mul3(R, A, T)
                    R[:] = T
            rot[r] = R
        _axis_rotation(2, pose[p, 5], A)  # root: Rz(yaw) Ry(pitch) Rx(roll)
        _axis_rotation(0, pose[p, 4], T)
        _mul3(A, T, R)
        _axis_rotation(1, pose[p, 3], A)
        _mul3(R, A, R_root)
        _mul3(R_root, rot[0], R_torso)
        o = out[p]
        for i in range(3):
            o[0, i] = pose[p, i]  # pelvis
        _offset(o[0], R_torso, 0.0, 0.0, L[0], o, 1)  # thorax
        _mul3(R_torso, rot[1], R_limb)
        _offset(o[1], R_limb, 0.0, 0.0, L[1], o, 14)  # head
        for side in range(2):  # left, right
            lat = 1.0 - 2.0 * side
            shoulder, elbow, wrist = 2 + 3 * side, 3 + 3 * side, 4 + 3 * side
            hip, knee, ankle = 8 + 3 * side, 9 + 3 * side, 10 + 3 * side
            _mul3(R_torso, rot[2 + side], R_limb)
            _offset(o[1], R_limb, 0.0, lat * L[2 + side], 0.0, o, shoulder)
            _mul3(R_torso, rot[4 + side], R)
            _offset(o[shoulder], R, 0.0, 0.0, -L[4 + side], o, elbow)
            _mul3(R, rot[6 + side], R_limb)
            _offset(o[elbow], R_limb, 0.0, 0.0, -L[6 + side], o, wrist)
            _offset(o[0], R_root, 0.0, lat * 0.5 * L[8], 0.0, o, hip)
            _mul3(R_root, rot[8 + side], R)
            _offset(o[hip], R, 0.0, 0.0, -L[9 + side], o, knee)
            _mul3(R, rot[10 + side], R_limb)
            _offset(o[knee], R_limb, 0.0, 0.0, -L[11 + side], o, ankle)


def forward_kinematics(pose: np.ndarray, shape: BodyShape) -> np.ndarray:
    """Joint positions of poses.

    Compiled (one loop over the poses, in chunks in numba's threads from
    :data:`PARALLEL_MIN_POSES` poses on); the products are summed in the order of
    :func:`eetrack.fixed_order.matmul3`, without BLAS, so the bits are the same on every
    machine and thread count (issue #15).

    Parameters
    ----------
    pose : ndarray of shape (P, 36) or (36,)
        Poses ``(r, o, theta)`` as described in the module docstring.
    shape : BodyShape

    Returns
    -------
    ndarray of shape (P, 15, 3) or (15, 3)
        World joint positions (metres) in docs/conventions.md order.
    """
    pose = np.ascontiguousarray(pose, dtype=np.float64)
    single = pose.ndim == 1
    if single:
        pose = pose[None]
    if pose.shape[-1] != N_DOF:
        raise ValueError(f"pose must have {N_DOF} entries, got shape {pose.shape}")
    lengths = np.array([shape.lengths[name] for name in _LENGTH_ORDER], dtype=np.float64)
    P = pose.shape[0]
    out = np.empty((P, len(JOINT_NAMES), 3))
    chunks = parallel_chunks(P, PARALLEL_MIN_POSES)
    if chunks:
        _fk_parallel(pose, _ROTATION_COLUMN, _ROTATION_SIGN, lengths, out, chunks)
    else:
        _fk_kernel(pose, _ROTATION_COLUMN, _ROTATION_SIGN, lengths, out, 0, P)
    return out[0] if single else out
