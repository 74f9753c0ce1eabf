"""The synthetic subject: a person made of ellipsoids, with its build and clothing.

The rendered subject is deliberately *not* the tracker's cone model: the torso is three
ellipsoids of elliptical cross-section (pelvis, abdomen, chest) plus a shoulder girdle, every limb
a chain of overlapping ellipsoids whose radii vary along it (thigh, calf and upper-arm bulges),
with an ellipsoidal head whose top is the ``head`` joint (HumanEva: top of the head), a nose,
hands beyond the wrists and feet reaching from the ankles forward and down to the floor. All of it
is built from the 15 joint positions and a few body dimensions (:class:`SubjectAppearance`,
:func:`body_ellipsoids`), so any 15-joint motion (a procedural gait, BVH mocap) can drive it.

Every ellipsoid belongs to a colour region (:data:`REGIONS`) and carries segment-fixed texture
coordinates, so that the clothing textures of :mod:`eetrack.synthetic.render` move with the body.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from eetrack.geometry.body import JOINT_NAMES, REFERENCE_STATURE_M, J
from eetrack.shapes import check_shape

__all__ = ["REGIONS", "REGION_INDEX", "Ellipsoids", "SubjectAppearance", "body_ellipsoids"]

#: Colour regions of the body; ``head`` is hair above the hairline and skin below.
REGIONS = ("shirt", "trousers", "skin", "hair", "shoes", "head")
#: Index of every region in :data:`REGIONS`.
REGION_INDEX = {name: i for i, name in enumerate(REGIONS)}


@dataclass(frozen=True)
class SubjectAppearance:
    """Body dimensions and clothing of the synthetic subject.

    Parameters
    ----------
    stature_m : float
        Standing height; every body dimension scales with it.
    girth : float
        Extra factor on the body's breadths and depths (about 0.9-1.12).
    shirt_bgr, trousers_bgr, skin_bgr, hair_bgr, shoes_bgr : tuple of float
        Base colours, BGR in [0, 255].
    long_sleeves : bool
        Shirt sleeves down to the wrists (else short sleeves and bare forearms).
    stripe_period_m : float
        Period of the shirt's stripes (across the torso and the sleeves).
    stripe_contrast : float
        Relative brightness change of the stripes (0: a plain shirt).
    hairline : float
        Height of the hairline on the head, -1 (long hair) to 1 (bald).
    texture_seed : int
        Seed of the noise textures of every region.
    """

    stature_m: float = REFERENCE_STATURE_M
    girth: float = 1.0
    shirt_bgr: tuple[float, float, float] = (60.0, 60.0, 170.0)
    trousers_bgr: tuple[float, float, float] = (120.0, 75.0, 40.0)
    skin_bgr: tuple[float, float, float] = (140.0, 170.0, 215.0)
    hair_bgr: tuple[float, float, float] = (30.0, 40.0, 60.0)
    shoes_bgr: tuple[float, float, float] = (35.0, 35.0, 40.0)
    long_sleeves: bool = False
    stripe_period_m: float = 0.06
    stripe_contrast: float = 0.25
    hairline: float = 0.2
    texture_seed: int = 0

    @classmethod
    def random(cls, rng: np.random.Generator, stature_m: float = REFERENCE_STATURE_M
               ) -> SubjectAppearance:
        """Plausible clothing colours, skin and hair tones and build.

        Parameters
        ----------
        rng : numpy.random.Generator
        stature_m : float
            Standing height of the subject.
        """
        def pick(palette):
            base = np.array(palette[rng.integers(len(palette))], dtype=np.float64)
            return tuple(float(c) for c in np.clip(base * rng.uniform(0.9, 1.1, 3), 0, 255))

        hsv = np.array([[[rng.uniform(0, 180), rng.uniform(70, 230), rng.uniform(90, 230)]]])
        shirt = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
        return cls(
            stature_m=float(stature_m),
            girth=float(rng.uniform(0.9, 1.12)),
            shirt_bgr=tuple(float(c) for c in shirt),
            trousers_bgr=pick([(130, 80, 40), (35, 35, 38), (105, 105, 110), (120, 165, 190),
                               (85, 50, 30), (60, 90, 70)]),
            skin_bgr=pick([(185, 205, 240), (150, 180, 225), (110, 150, 200), (80, 110, 160),
                           (55, 75, 115)]),
            hair_bgr=pick([(20, 20, 25), (30, 45, 70), (50, 90, 140), (120, 170, 200),
                           (110, 110, 115)]),
            shoes_bgr=pick([(30, 30, 32), (225, 225, 230), (40, 60, 90), (90, 60, 40)]),
            long_sleeves=bool(rng.integers(2)),
            stripe_period_m=float(rng.uniform(0.03, 0.10)),
            stripe_contrast=float(0.0 if rng.random() < 0.35 else rng.uniform(0.15, 0.35)),
            hairline=float(rng.uniform(-0.4, 0.5)),
            texture_seed=int(rng.integers(2**31)),
        )

    def colours(self) -> np.ndarray:
        """Base colour of every region in :data:`REGIONS` order (``head`` as skin), (6, 3)."""
        return np.array([self.shirt_bgr, self.trousers_bgr, self.skin_bgr, self.hair_bgr,
                         self.shoes_bgr, self.skin_bgr])


# ---------------------------------------------------------------------------- body geometry
@dataclass(frozen=True, eq=False)
class Ellipsoids:
    """The body as E ellipsoids.

    Parameters
    ----------
    centres : ndarray of shape (E, 3)
        Metres, world.
    frames : ndarray of shape (E, 3, 3)
        Columns: the unit axes of every ellipsoid in the world.
    radii : ndarray of shape (E, 3)
        Semi-axes along the columns of ``frames``, metres.
    texture_origins : ndarray of shape (E, 3)
    texture_frames : ndarray of shape (E, 3, 3)
        Segment-fixed texture coordinates ``q = T^T (X - o)`` shared by the ellipsoids of a
        segment, so that textures run continuously across them; ``q[2]`` runs along the segment.
    regions : ndarray of shape (E,) of int
        Index into :data:`REGIONS`.
    """

    centres: np.ndarray
    frames: np.ndarray
    radii: np.ndarray
    texture_origins: np.ndarray
    texture_frames: np.ndarray
    regions: np.ndarray


#: Limb pieces at 1.75 m: (centre and half-length as fractions of the segment, forward radius,
#: lateral radius, forward offset; metres).
_LIMB_PIECES = {
    "thigh": ((0.12, 0.28, 0.085, 0.080, -0.005), (0.38, 0.32, 0.080, 0.076, 0.008),
              (0.66, 0.30, 0.066, 0.064, 0.006), (0.88, 0.20, 0.054, 0.054, 0.0)),
    "shin": ((0.12, 0.22, 0.050, 0.050, -0.004), (0.33, 0.28, 0.056, 0.050, -0.014),
             (0.62, 0.28, 0.043, 0.040, -0.006), (0.86, 0.22, 0.034, 0.034, 0.0)),
    "upperarm": ((0.25, 0.36, 0.046, 0.046, 0.0), (0.55, 0.36, 0.043, 0.042, 0.0),
                 (0.85, 0.26, 0.037, 0.039, 0.0)),
    "forearm": ((0.20, 0.34, 0.037, 0.043, 0.0), (0.50, 0.34, 0.033, 0.037, 0.0),
                (0.80, 0.30, 0.026, 0.031, 0.0)),
}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _orthogonal(v: np.ndarray, axis: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Unit component of ``v`` orthogonal to the unit ``axis`` (``fallback`` if degenerate)."""
    w = v - axis * (v @ axis)
    if np.linalg.norm(w) < 1e-3:
        w = fallback - axis * (fallback @ axis)
    return _unit(w)


class _Builder:
    """Collects ellipsoids; lengths are given at 1.75 m and scaled by the subject."""

    def __init__(self, subject: SubjectAppearance):
        self.s = subject.stature_m / REFERENCE_STATURE_M
        self.g = subject.girth
        self.rows: list[tuple] = []

    def add(self, centre, frame, radii, region: str, texture_origin=None, texture_frame=None):
        self.rows.append((centre, frame, radii, centre if texture_origin is None else
                          texture_origin, frame if texture_frame is None else texture_frame,
                          REGION_INDEX[region]))

    def build(self) -> Ellipsoids:
        cols = list(zip(*self.rows, strict=True))
        return Ellipsoids(*(np.array(c, dtype=np.float64) for c in cols[:5]),
                          regions=np.array(cols[5], dtype=np.int64))


def _limb(b: _Builder, proximal, distal, forward, kind: str, regions: tuple[str, ...]) -> None:
    """A chain of ellipsoids between two joints, its cross-section oriented by ``forward``."""
    axis = distal - proximal
    length_m = np.linalg.norm(axis)
    along = axis / length_m
    fwd = _orthogonal(forward, along, np.array([0.0, 0.0, 1.0]))
    frame = np.stack([fwd, np.cross(along, fwd), along], axis=1)
    for (c, h, rf, rl, off), region in zip(_LIMB_PIECES[kind], regions, strict=True):
        centre = proximal + along * c * length_m + fwd * off * b.s
        b.add(centre, frame, (rf * b.s * b.g, rl * b.s * b.g, h * length_m), region,
              proximal, frame)


def _add_side(b: _Builder, P: dict, side: str, lat: float, axes: tuple, frames: tuple,
              walk: np.ndarray, forearm_region: str) -> None:
    """The ellipsoids of one side's leg, arm, hand and foot (:func:`body_ellipsoids`).

    ``side`` ``l`` or ``r`` (``lat`` +1 or -1); ``axes``: the pelvis's forward axis, the chest's
    forward and sideways axes; ``frames``: the pelvis and waist frames (3, 3); ``walk``: the
    walking direction, horizontal unit.
    """
    s, g = b.s, b.g
    up = np.array([0.0, 0.0, 1.0])
    x_pelvis, x_chest, y_chest = axes
    pelvis_f, waist_f = frames
    sh, el, wr = P[f"{side}_shoulder"], P[f"{side}_elbow"], P[f"{side}_wrist"]
    hip, kn, an = P[f"{side}_hip"], P[f"{side}_knee"], P[f"{side}_ankle"]
    _limb(b, hip, kn, x_pelvis, "thigh", ("trousers",) * 4)
    _limb(b, kn, an, x_pelvis, "shin", ("trousers",) * 4)
    b.add(kn, np.eye(3), (0.052 * s * g,) * 3, "trousers", hip, pelvis_f)
    _limb(b, sh, el, x_chest, "upperarm", ("shirt", "shirt", forearm_region))
    _limb(b, el, wr, x_chest, "forearm", (forearm_region,) * 3)
    upper = _unit(el - sh)
    fwd = _orthogonal(x_chest, upper, up)
    b.add(sh + upper * 0.02 * s - y_chest * lat * 0.01 * s,
          np.stack([fwd, np.cross(upper, fwd), upper], axis=1),
          (0.05 * s * g, 0.05 * s * g, 0.065 * s), "shirt", P["pelvis"], waist_f)
    b.add(el, np.eye(3), (0.036 * s * g,) * 3, forearm_region)
    # hand: palm facing the body, thumb forward
    fore = _unit(wr - el)
    fwd = _orthogonal(x_chest, fore, up)
    b.add(wr + fore * 0.075 * s, np.stack([fwd, np.cross(fore, fwd), fore], axis=1),
          (0.04 * s, 0.02 * s, 0.085 * s), "skin")
    # foot and heel: along the walking direction turned out by 7 degrees, down to the floor
    toe_out = np.deg2rad(7.0) * lat
    foot_dir = np.cos(toe_out) * walk + np.sin(toe_out) * np.cross(up, walk)
    foot_f = np.stack([foot_dir, np.cross(up, foot_dir), up], axis=1)
    b.add(an + foot_dir * 0.06 * s - up * 0.042 * s, foot_f,
          (0.125 * s, 0.048 * s * g, 0.042 * s), "shoes", an, foot_f)
    b.add(an - foot_dir * 0.03 * s - up * 0.04 * s, foot_f,
          (0.05 * s, 0.042 * s * g, 0.045 * s), "shoes", an, foot_f)


def body_ellipsoids(joints: np.ndarray, subject: SubjectAppearance) -> Ellipsoids:
    """The subject's ellipsoids for one pose.

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
        Joint positions (metres, docs/conventions.md order, head = top of the head).
    subject : SubjectAppearance

    Returns
    -------
    Ellipsoids
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape(joints, (len(JOINT_NAMES), 3), "joints", finite=True)
    P = {name: joints[i] for name, i in J.items()}
    b = _Builder(subject)
    s, g = b.s, b.g
    up = np.array([0.0, 0.0, 1.0])
    # torso frames: the axis pelvis -> thorax; sideways from the hips and from the shoulders
    torso = P["thorax"] - P["pelvis"]
    torso_m = np.linalg.norm(torso)
    z = torso / torso_m
    y_pelvis = _orthogonal(P["l_hip"] - P["r_hip"], z, np.cross(z, [1.0, 0.0, 0.0]))
    y_chest = _orthogonal(P["l_shoulder"] - P["r_shoulder"], z, y_pelvis)
    y_waist = _orthogonal(y_pelvis + y_chest, z, y_pelvis)
    pelvis_f, waist_f, chest_f = (np.stack([np.cross(y, z), y, z], axis=1)
                                  for y in (y_pelvis, y_waist, y_chest))
    x_pelvis, x_chest = pelvis_f[:, 0], chest_f[:, 0]
    b.add(P["pelvis"] + z * 0.02 * s - x_pelvis * 0.01 * s, pelvis_f,
          (0.105 * s * g, 0.17 * s * g, 0.13 * s), "trousers", P["pelvis"])
    b.add(P["pelvis"] + z * 0.40 * torso_m, waist_f, (0.10 * s * g, 0.145 * s * g,
                                                      0.32 * torso_m), "shirt", P["pelvis"])
    b.add(P["pelvis"] + z * 0.70 * torso_m, chest_f, (0.11 * s * g, 0.155 * s * g,
                                                      0.36 * torso_m), "shirt", P["pelvis"],
          waist_f)
    half_shoulders_m = 0.5 * np.linalg.norm(P["l_shoulder"] - P["r_shoulder"])
    b.add(P["thorax"] - z * 0.04 * s, chest_f, (0.075 * s * g, 0.95 * half_shoulders_m,
                                                0.06 * s), "shirt", P["pelvis"], waist_f)
    # neck, head (its top is the head joint) and nose
    n = _unit(P["head"] - P["thorax"])
    x_head = _orthogonal(x_chest, n, x_pelvis)
    head_f = np.stack([x_head, np.cross(n, x_head), n], axis=1)
    b.add(P["thorax"] + n * 0.05 * s, head_f, (0.05 * s * g, 0.055 * s * g, 0.08 * s), "skin")
    head_c = P["head"] - n * 0.12 * s
    b.add(head_c, head_f, (0.10 * s, 0.078 * s, 0.12 * s), "head")
    b.add(head_c + x_head * 0.094 * s - n * 0.02 * s, head_f, (0.02 * s, 0.012 * s, 0.025 * s),
          "skin", head_c, head_f)
    # limbs
    forearm_region = "shirt" if subject.long_sleeves else "skin"
    walk = x_pelvis + x_chest
    walk = walk - up * (walk @ up)
    walk = _unit(walk) if np.linalg.norm(walk) > 1e-3 else _orthogonal(x_pelvis, up, up)
    for side, lat in (("l", 1.0), ("r", -1.0)):
        _add_side(b, P, side, lat, (x_pelvis, x_chest, y_chest), (pelvis_f, waist_f), walk,
                  forearm_region)
    return b.build()
