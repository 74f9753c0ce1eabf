"""HumanEva-I's 20 limb end points from the mocap at fractional rows (§5-6).

Section numbers (§) refer to ``docs/humaneva-format.md``. The 20 limb end points
(:data:`eetrack.datasets.humaneva.joints.ENDPOINT_NAMES`) are built from the Plug-in-Gait virtual
points
exactly as ``mocap_stream/cur_frame`` does, with one deliberate difference: a segment rotation
between two mocap rows is interpolated with a standard (shortest-path) slerp, not the toolbox
slerp that can take the long way round (§5.2); at integer rows both agree. A frame is invalid
(§6) when one of the 39 physical markers is missing (coordinate sum 0) in row ``floor(t)`` or
``ceil(t)``; where the official code would warn (a needed virtual point missing: identity axes)
or stop (axes not orthogonal, "Bad marker data", tested here on |dot|) the frame is invalid too
and its end points are NaN. ``r``, the torso radius that tilts the torso, is
:func:`eetrack.datasets.humaneva.measurements.torso_radius_m`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from eetrack.datasets.humaneva.layout import HumanEvaError
from eetrack.datasets.humaneva.mocap import Mocap, is_missing

__all__ = ["PHYSICAL_MARKERS", "SEGMENTS", "pose_endpoints"]

TORSO_OFFSET_M = 0.050  # torsoDistal lies 50 mm behind the pelvis origin (mid-ASIS)
HEAD_LENGTH_M = 0.316103  # fixed head length (L18)
ORTHOGONALITY_TOL = 1e-4  # largest |dot| of two segment axes ("Bad marker data")

#: the 39 physical markers whose presence decides validity; "A|B": the first of either label
PHYSICAL_MARKERS = (
    "RASI", "LASI", "LPSI", "RPSI", "STRN", "T10", "C7", "CLAV", "RBAK", "LSHO", "RSHO", "LUPA",
    "RUPA", "LELB", "RELB", "LFRM|LFRA", "RFRM|RFRA", "LWRA", "LWRB", "RWRA", "RWRB", "LFIN",
    "RFIN", "LTHI", "RTHI", "LKNE", "RKNE", "LTIB", "RTIB", "LANK", "RANK", "LHEE", "RHEE",
    "LTOE", "RTOE", "LFHD", "RFHD", "LBHD", "RBHD",
)
#: Plug-in-Gait segments (origin label; columns origin, +z, +x, +y follow) turned into frames
SEGMENTS = ("PELO", "TRXO", "HEDO", "LFEO", "RFEO", "LTIO", "RTIO", "LCLO", "RCLO", "LHUO",
            "RHUO", "LRAO", "RRAO")


def _roty(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """``Ry(angle) @ v`` for the matrix rows (c, 0, -s), (0, 1, 0), (s, 0, c) (§5.4); (T, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 2], v[:, 1], s * v[:, 0] + c * v[:, 2]], axis=-1)


class _Sampler:
    """The mocap at fractional rows: points lerped, segment rotations slerped, lengths (§5)."""

    def __init__(self, mocap: Mocap, t: np.ndarray):
        t = np.asarray(t, dtype=np.float64)
        f = np.floor(t).astype(np.int64)
        if t.ndim != 1 or t.size == 0 or f.min() < 1 or np.ceil(t).max() > mocap.n_rows:
            raise HumanEvaError(f"{mocap.path}: mocap rows must be a non-empty (T,) array within "
                                f"1..{mocap.n_rows} (1-based)")
        self.mocap, self.a = mocap, t - f
        self.lo = f - 1  # 0-based row floor(t)
        self.hi = np.where(self.a > 0, f, f - 1)  # 0-based row floor(t) + 1, or floor(t) if a = 0
        self.bad = np.zeros(t.size, bool)  # needed virtual points missing or axes not orthogonal

    def rows(self, column: int) -> tuple[np.ndarray, np.ndarray]:
        m = self.mocap.markers[:, column]
        return m[self.lo], m[self.hi]

    def point(self, name: str) -> np.ndarray:
        """(T, 3): the lerped point of a label; a missing one marks the frame bad."""
        lo, hi = self.rows(self.mocap.column(name))
        self.bad |= is_missing(lo) | is_missing(hi)
        return (1.0 - self.a)[:, None] * lo + self.a[:, None] * hi

    def axes(self, segment: str) -> np.ndarray:
        """(T, 3, 3) world_from_segment rotation, columns x, y, z, slerped between rows."""
        o = self.mocap.column(segment)
        if o + 3 >= len(self.mocap.labels):
            raise HumanEvaError(f"{self.mocap.path}: segment {segment} needs 3 columns after "
                                f"its origin column {o}")
        ends = []
        for row in (self.lo, self.hi):
            m = self.mocap.markers[row]
            origin, zp, xp, yp = (m[:, o + i] for i in range(4))
            u = np.stack([xp - origin, yp - origin, zp - origin], axis=-1)  # columns x, y, z
            norm = np.linalg.norm(u, axis=1, keepdims=True)
            bad = (is_missing(origin) | is_missing(zp) | is_missing(xp) | is_missing(yp)
                   | np.any(norm[:, 0] == 0, axis=1))
            u = np.where(bad[:, None, None], np.eye(3), u / np.where(norm > 0, norm, 1.0))
            dots = np.abs(np.einsum("tij,tik->tjk", u, u)[:, [0, 0, 1], [1, 2, 2]])
            self.bad |= bad | np.any(dots > ORTHOGONALITY_TOL, axis=1) | (np.linalg.det(u) <= 0)
            ends.append(Rotation.from_matrix(u))
        step = (ends[0].inv() * ends[1]).as_rotvec()  # shortest path
        return (ends[0] * Rotation.from_rotvec(self.a[:, None] * step)).as_matrix()

    def length(self, a: str, b: str) -> np.ndarray:
        """(T,) mean |a - b| over rows floor(t), ceil(t), skipping rows where one is missing."""
        total, count = np.zeros(self.a.size), np.zeros(self.a.size)
        for row in (self.lo, self.hi):
            pa = self.mocap.markers[row, self.mocap.column(a)]
            pb = self.mocap.markers[row, self.mocap.column(b)]
            ok = ~(is_missing(pa) | is_missing(pb))
            total += np.where(ok, np.linalg.norm(pa - pb, axis=-1), 0.0)
            count += ok
        with np.errstate(invalid="ignore", divide="ignore"):
            return total / count


def _physical_valid(mocap: Mocap, sampler: _Sampler) -> np.ndarray:
    """(T,): no physical marker has coordinate sum 0 in rows floor(t), ceil(t) (§6)."""
    columns = []
    for name in PHYSICAL_MARKERS:  # "A|B": the smaller column of the spellings present
        found = [i for i in map(mocap.find, name.split("|")) if i is not None]
        if not found:
            raise HumanEvaError(f"{mocap.path}: no point labelled {name!r} in POINT/LABELS")
        columns.append(min(found))
    valid = np.ones(sampler.a.size, bool)
    for row in (sampler.lo, sampler.hi):
        valid &= np.all(mocap.markers[row][:, columns].sum(axis=-1) != 0.0, axis=1)
    return valid


def _arm(s: _Sampler, side: str, offset_m: float) -> list[np.ndarray]:
    """upperArmProximal, upperArmDistal, lowerArmProximal, lowerArmDistal of one side (T, 3)."""
    shoulder, elbow = s.point(f"{side}CLO"), s.point(f"{side}HUO")
    humerus, radius = s.axes(f"{side}HUO"), s.axes(f"{side}RAO")
    L_upper, L_lower = s.length(f"{side}CLO", f"{side}HUO"), s.length(f"{side}HUO", f"{side}RAO")
    phi = np.arctan2(offset_m / 2.0, L_upper)
    down = np.zeros((phi.size, 3))
    down[:, 2] = -L_upper
    diff = elbow - (shoulder + np.einsum("tij,tj->ti", humerus, down))  # elbow origin move
    upper_distal = shoulder + np.einsum("tij,tj->ti", humerus, _roty(down, -phi))
    lower_proximal = upper_distal + diff
    down[:, 2] = -L_lower
    lower_distal = lower_proximal + np.einsum("tij,tj->ti", radius, _roty(down, phi))
    return [shoulder, upper_distal, lower_proximal, lower_distal]


def _leg(s: _Sampler, side: str) -> list[np.ndarray]:
    """upperLegProximal, upperLegDistal, lowerLegProximal, lowerLegDistal of one side (T, 3).

    The thigh and tibia transforms are flipped (z -> -z), so the distal ends lie along -z.
    """
    hip, knee = s.point(f"{side}FEP"), s.point(f"{side}FEO")
    femur, tibia = s.axes(f"{side}FEO"), s.axes(f"{side}TIO")
    L_thigh = s.length(f"{side}FEP", f"{side}FEO")
    L_shin = s.length(f"{side}FEO", f"{side}TIO")
    return [hip, hip - L_thigh[:, None] * femur[:, :, 2], knee,
            knee - L_shin[:, None] * tibia[:, :, 2]]


def pose_endpoints(mocap: Mocap, t, torso_radius: float, shoulder_offsets_m: tuple[float, float]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The 20 end points at fractional mocap rows (``mocap_stream/cur_frame``, §5-6).

    Parameters
    ----------
    mocap : Mocap
    t : ndarray of shape (T,)
        1-based fractional mocap rows, ``1 <= t`` and ``ceil(t) <= F``.
    torso_radius : float
        ``r`` of :func:`eetrack.datasets.humaneva.measurements.torso_radius_m`, metres.
    shoulder_offsets_m : (float, float)
        Left and right ``ShoulderOffset`` of the ``.mp``, metres.

    Returns
    -------
    endpoints : ndarray of shape (T, 20, 3)
        Metres, :data:`eetrack.datasets.humaneva.joints.ENDPOINT_NAMES` order; NaN where they cannot
        be computed.
    valid : ndarray of shape (T,) of bool
    """
    for segment in SEGMENTS:  # every segment must be present (the official code needs them all)
        mocap.column(segment)
    s = _Sampler(mocap, t)
    for segment in ("TRXO", "LCLO", "RCLO"):  # built by cur_frame, not used by the end points
        s.axes(segment)
    pelvis_axes = s.axes("PELO")
    pelvis = s.point("PELO")
    L1 = s.length("TRXO", "PELO")
    theta = np.arctan2(torso_radius / 2.0, L1)
    torso_distal = pelvis - TORSO_OFFSET_M * pelvis_axes[:, :, 0]
    up = np.zeros((theta.size, 3))
    up[:, 2] = L1
    torso_proximal = torso_distal + np.einsum("tij,tj->ti", pelvis_axes, _roty(up, theta))
    head_proximal = s.point("TRXO")
    head_distal = head_proximal + HEAD_LENGTH_M * s.axes("HEDO")[:, :, 2]
    points = [torso_distal, torso_proximal, head_proximal,
              *_arm(s, "L", shoulder_offsets_m[0]), *_arm(s, "R", shoulder_offsets_m[1]),
              *_leg(s, "L"), *_leg(s, "R"), head_distal]
    endpoints = np.stack(points, axis=1)
    valid = _physical_valid(mocap, s) & ~s.bad & np.isfinite(endpoints).all(axis=(1, 2))
    endpoints[s.bad] = np.nan
    return endpoints, valid
