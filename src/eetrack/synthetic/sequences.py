"""Synthetic multi-view sequences: a person made of ellipsoids walking in a textured room.

The rendered subject is deliberately *not* the tracker's cone model: the torso is three
ellipsoids of elliptical cross-section (pelvis, abdomen, chest) plus a shoulder girdle, every limb
a chain of overlapping ellipsoids whose radii vary along it (thigh, calf and upper-arm bulges),
with an ellipsoidal head whose top is the ``head`` joint (HumanEva: top of the head), a nose,
hands beyond the wrists and feet reaching from the ankles forward and down to the floor. All of it
is built from the 15 joint positions and a few body dimensions (:class:`SubjectAppearance`), so
any 15-joint motion (a procedural gait, BVH mocap) can drive it.

Rendering is ray casting. Every pixel has a unit viewing ray ``d`` from the camera centre ``C``
(:func:`pixel_rays`, through :meth:`Camera.rays`, so lens distortion is exact). An ellipsoid with
centre ``c``, axes ``F`` (columns) and radii ``r`` is the unit sphere in the coordinates
``p = M (X - c)``, ``M = diag(1/r) F^T``; the ray hits it at the smallest positive root of
``|M (C - c) + s M d|^2 = 1``. Only the rays inside the ellipsoid's projected bounding box are
tested; a z-buffer keeps the nearest hit. The surface normal ``M^T p`` gives Lambertian shading
(a fixed light plus ambient); clothing colours per body region carry stripes and band-limited
noise evaluated in segment-fixed coordinates, so the texture moves with the body.

The room (floor tiles, walls with posters, lines and furniture, a ceiling) is ray cast once per
camera (:func:`room_background`); per frame the body is composited over it, blurred mildly and
given Gaussian sensor noise (:func:`sensor_effects`). :func:`synthesize` writes a sequence folder
(:func:`eetrack.datasets.sequence.write_sequence`) from a seed alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from eetrack.geometry.body import JOINT_NAMES, REFERENCE_STATURE_M, BodyShape, J, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.io.mocap import load_mocap, split_at_jumps
from eetrack.io.sequence import GroundTruth, write_sequence
from eetrack.synthetic.gait import GaitParameters, walking_poses

__all__ = [
    "REGIONS",
    "Ellipsoids",
    "SubjectAppearance",
    "body_ellipsoids",
    "centre_walk",
    "default_cameras",
    "pixel_rays",
    "render_frame",
    "room_background",
    "sensor_effects",
    "synthesize",
    "synthesize_from_joints",
    "synthesize_from_mocap",
]

#: Colour regions of the body; ``head`` is hair above the hairline and skin below.
REGIONS = ("shirt", "trousers", "skin", "hair", "shoes", "head")
_R = {name: i for i, name in enumerate(REGIONS)}
#: Direction towards the light (world, Z up) and the ambient and diffuse shares.
LIGHT_DIRECTION = np.array([0.35, 0.25, 1.0]) / np.linalg.norm([0.35, 0.25, 1.0])
AMBIENT, DIFFUSE = 0.42, 0.68
#: Focal length of the default cameras for 640-pixel-wide images (HumanEva C1: fx ~ 765).
DEFAULT_FOCAL_PX = 760.0
#: HumanEva S1 C1 distortion (k1, k2, p1, p2, k3), see shared/humaneva/FORMAT.md section 9.
HUMANEVA_C1_DISTORTION = (-0.289415, 0.105962, -0.001358, 0.001130, 0.0)


# ----------------------------------------------------------------------------------- cameras
def default_cameras(n_cameras: int = 3, distortion: bool = False,
                    size: tuple[int, int] = (640, 480)) -> list[Camera]:
    """A HumanEva-like rig around the capture volume.

    Cameras 4.9-5.0 m from the origin, 1.4-1.55 m high, looking at a point 0.85 m above the origin
    (the centre of the walked circle), focal 760 px for 640-pixel-wide images (scaled with the
    width). Three cameras are spread over 270 degrees of azimuth (0, 135, 270 plus 10 degrees),
    four or more evenly around the volume.

    Parameters
    ----------
    n_cameras : int
    distortion : bool
        Give the lenses HumanEva C1's radial and tangential distortion (slightly varied per
        camera) instead of none.
    size : tuple of int
        Image ``(width, height)``.

    Returns
    -------
    list of Camera
        Named ``C1``, ``C2``, ...
    """
    if n_cameras < 1:
        raise ValueError(f"n_cameras must be at least 1, got {n_cameras}")
    step_deg = 135.0 if n_cameras <= 3 else 360.0 / n_cameras
    focal_px = DEFAULT_FOCAL_PX * size[0] / 640.0
    cameras = []
    for k in range(n_cameras):
        azimuth = np.deg2rad(10.0 + k * step_deg)
        distance_m = (5.0, 4.9)[k % 2]
        height_m = (1.5, 1.45, 1.55, 1.4)[k % 4]
        eye = (distance_m * np.cos(azimuth), distance_m * np.sin(azimuth), height_m)
        dist = None
        if distortion:
            vary = 1.0 + 0.06 * ((k % 3) - 1)
            k1, k2, p1, p2, k3 = HUMANEVA_C1_DISTORTION
            dist = (k1 * vary, k2 * vary, p1 * (-1) ** k, p2, k3)
        cameras.append(Camera.look_at(f"C{k + 1}", size, focal_px, eye, (0.0, 0.0, 0.85),
                                      dist=dist))
    return cameras


def pixel_rays(camera: Camera) -> np.ndarray:
    """Unit viewing rays of all pixels (world frame), computed once per camera.

    Parameters
    ----------
    camera : Camera

    Returns
    -------
    ndarray of shape (H, W, 3)
        ``camera.centre + s * rays[v, u]`` projects to pixel ``(u, v)``.
    """
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64),
                       np.arange(camera.height, dtype=np.float64))
    return camera.rays(np.stack([u, v], axis=-1))


# ---------------------------------------------------------------------------------- subject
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
                          _R[region]))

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


def body_ellipsoids(joints: np.ndarray, subject: SubjectAppearance) -> Ellipsoids:
    """The subject's ellipsoids for one pose.

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
        Joint positions (metres, DESIGN.md order, head = top of the head).
    subject : SubjectAppearance

    Returns
    -------
    Ellipsoids
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape != (len(JOINT_NAMES), 3) or not np.all(np.isfinite(joints)):
        raise ValueError(f"joints must be finite with shape (15, 3), got {joints.shape}")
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
    return b.build()


# ------------------------------------------------------------------------------- ray casting
def _screen_boxes(ell: Ellipsoids, camera: Camera) -> np.ndarray:
    """Pixel bounding boxes ``(u0, u1, v0, v1)`` (half-open) of every ellipsoid, shape (E, 4)."""
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, 8).T  # (8, 3)
    corners = ell.centres[:, None] + np.einsum("eij,ekj->eki", ell.frames,
                                               signs * ell.radii[:, None])
    pix, depth = camera.project(corners, return_depth=True)
    w, h = camera.size
    lo = np.floor(pix.min(axis=1)).astype(np.int64) - 1
    hi = np.ceil(pix.max(axis=1)).astype(np.int64) + 2
    near = (depth < 0.05).any(axis=1)  # a box reaching behind the camera: test everything
    lo[near], hi[near] = 0, (w, h)
    return np.stack([np.clip(lo[:, 0], 0, w), np.clip(hi[:, 0], 0, w),
                     np.clip(lo[:, 1], 0, h), np.clip(hi[:, 1], 0, h)], axis=1)


def _cast(ell: Ellipsoids, camera: Camera, rays: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest ellipsoid along every pixel ray.

    Returns
    -------
    depth : ndarray of shape (H, W)
        Distance along the ray (metres), inf where no ellipsoid is hit.
    index : ndarray of shape (H, W) of int
        Ellipsoid index, -1 where none is hit.
    to_unit : ndarray of shape (E, 3, 3)
        ``M = diag(1/r) F^T`` of every ellipsoid.
    """
    h, w = rays.shape[:2]
    depth = np.full((h, w), np.inf)
    index = np.full((h, w), -1, dtype=np.int64)
    to_unit = ell.frames.transpose(0, 2, 1) / ell.radii[:, :, None]
    origins = np.einsum("eij,ej->ei", to_unit, camera.centre - ell.centres)
    for e, (u0, u1, v0, v1) in enumerate(_screen_boxes(ell, camera)):
        if u1 <= u0 or v1 <= v0:
            continue
        d = rays[v0:v1, u0:u1] @ to_unit[e].T
        a = np.sum(d * d, axis=-1)
        half_b = d @ origins[e]
        c = origins[e] @ origins[e] - 1.0
        disc = half_b * half_b - a * c
        hit = disc > 0
        s = np.where(hit, (-half_b - np.sqrt(np.where(hit, disc, 0.0))) / a, np.inf)
        zbuf = depth[v0:v1, u0:u1]
        closer = (s > 0) & (s < zbuf)
        zbuf[closer] = s[closer]
        index[v0:v1, u0:u1][closer] = e
    return depth, index, to_unit


@lru_cache(maxsize=64)
def _texture_waves(seed: int, n_waves: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise waves of every region: wave vectors (R, K, 3) rad/m, phases (R, K), amplitudes."""
    rng = np.random.default_rng(seed)
    R = len(REGIONS)
    directions = rng.normal(size=(R, n_waves, 3))
    directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
    wavelength_m = rng.uniform(0.015, 0.15, (R, n_waves))
    vectors = directions * (2 * np.pi / wavelength_m)[..., None]
    strength = np.array([0.08, 0.12, 0.04, 0.15, 0.06, 0.04])  # per region, REGIONS order
    amplitudes = strength[:, None] * rng.uniform(0.5, 1.0, (R, n_waves)) / np.sqrt(n_waves)
    return vectors, rng.uniform(0, 2 * np.pi, (R, n_waves)), amplitudes


def _shade(ell: Ellipsoids, to_unit: np.ndarray, subject: SubjectAppearance, eye: np.ndarray,
           rays: np.ndarray, depth: np.ndarray, index: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Colours of the body pixels: ``(pixels (N, 2) as (v, u), colours (N, 3) BGR floats)``."""
    v, u = np.nonzero(index >= 0)
    e = index[v, u]
    d = rays[v, u]
    X = eye + depth[v, u][:, None] * d
    p = np.einsum("nij,nj->ni", to_unit[e], X - ell.centres[e])  # on the unit sphere
    normal = np.einsum("nij,nj->ni", ell.frames[e], p / ell.radii[e])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    q = np.einsum("nji,nj->ni", ell.texture_frames[e], X - ell.texture_origins[e])
    region = ell.regions[e].copy()
    head = region == _R["head"]
    hair = head & (p[:, 2] - 0.45 * p[:, 0] > subject.hairline)
    region[hair] = _R["hair"]
    vectors, phases, amplitudes = _texture_waves(subject.texture_seed)
    noise = np.sum(amplitudes[region] * np.sin(np.einsum("nkj,nj->nk", vectors[region], q)
                                               + phases[region]), axis=1)
    shirt = region == _R["shirt"]
    stripes = np.zeros_like(noise)
    stripes[shirt] = subject.stripe_contrast * np.tanh(
        3.0 * np.sin(2 * np.pi * q[shirt, 2] / subject.stripe_period_m))
    light = AMBIENT + DIFFUSE * np.clip(normal @ LIGHT_DIRECTION, 0.0, None)
    colour = subject.colours()[region] * ((1.0 + noise + stripes) * light)[:, None]
    return np.stack([v, u], axis=1), colour


def render_frame(joints: np.ndarray, camera: Camera, subject: SubjectAppearance,
                 background: np.ndarray, rays: np.ndarray | None = None) -> np.ndarray:
    """Render the subject in one pose over a background image (no sensor noise).

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
        Joint positions, metres, world (DESIGN.md order).
    camera : Camera
    subject : SubjectAppearance
    background : ndarray of shape (H, W, 3), uint8
        BGR image of the empty scene (e.g. :func:`room_background`).
    rays : ndarray of shape (H, W, 3), optional
        :func:`pixel_rays` of the camera; pass it when rendering many frames.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        BGR image.
    """
    w, h = camera.size
    if background.shape != (h, w, 3) or background.dtype != np.uint8:
        raise ValueError(f"background must be uint8 of shape {(h, w, 3)} for camera "
                         f"{camera.name!r}, got {background.dtype} {background.shape}")
    rays = pixel_rays(camera) if rays is None else rays
    if rays.shape != (h, w, 3):
        raise ValueError(f"rays must have shape {(h, w, 3)}, got {rays.shape}")
    ell = body_ellipsoids(joints, subject)
    depth, index, to_unit = _cast(ell, camera, rays)
    pixels, colour = _shade(ell, to_unit, subject, camera.centre, rays, depth, index)
    image = background.copy()
    image[pixels[:, 0], pixels[:, 1]] = np.clip(colour + 0.5, 0, 255).astype(np.uint8)
    return image


def sensor_effects(image: np.ndarray, rng: np.random.Generator, noise_sigma: float = 3.0,
                   blur_sigma_px: float = 0.7) -> np.ndarray:
    """Mild optical blur, then Gaussian sensor noise.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
    rng : numpy.random.Generator
    noise_sigma : float
        Standard deviation of the noise, grey levels.
    blur_sigma_px : float
        Standard deviation of the Gaussian blur, pixels (0: none).

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
    """
    out = cv2.GaussianBlur(image, (0, 0), blur_sigma_px) if blur_sigma_px > 0 else image
    noisy = out + noise_sigma * rng.standard_normal(out.shape, dtype=np.float32)
    return np.clip(noisy + 0.5, 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------------- room
def _noise_image(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Tileable band-limited noise in about [-1, 1], shape (size, size), float32."""
    freq = np.fft.fftfreq(size)
    fx, fy = np.meshgrid(freq, freq)
    spectrum = (rng.normal(size=(size, size)) + 1j * rng.normal(size=(size, size))) / (
        np.hypot(fx, fy) * size + 2.0) ** 1.3
    noise = np.real(np.fft.ifft2(spectrum))
    return (noise / (3.0 * noise.std())).astype(np.float32)


def _sample(noise: np.ndarray, a: np.ndarray, b: np.ndarray, period_m: float) -> np.ndarray:
    """Bilinear samples of a tileable noise image at surface coordinates ``(a, b)`` (metres)."""
    n = noise.shape[0]
    fa, fb = a * (n / period_m), b * (n / period_m)
    ia, ib = np.floor(fa).astype(np.int64), np.floor(fb).astype(np.int64)
    wa, wb = fa - ia, fb - ib
    ia, ib = ia % n, ib % n
    ja, jb = (ia + 1) % n, (ib + 1) % n
    return ((1 - wb) * ((1 - wa) * noise[ib, ia] + wa * noise[ib, ja])
            + wb * ((1 - wa) * noise[jb, ia] + wa * noise[jb, ja]))


@dataclass(frozen=True, eq=False)
class _Room:
    """The random room: its size, surface colours, wall decorations and furniture."""

    half_x_m: float
    half_y_m: float
    height_m: float
    tile_m: float
    floor_bgr: np.ndarray  # (3,)
    wall_bgr: np.ndarray  # (4, 3): walls x-, x+, y-, y+
    posters: list  # per wall: list of (s0, s1, z0, z1, colour (3,), pattern, freq)
    lines: list  # per wall: list of (horizontal?, position, width, colour)
    boxes: np.ndarray  # (B, 2, 3) min and max corners
    box_bgr: np.ndarray  # (B, 3)
    noise: np.ndarray  # (256, 256)
    tile_jitter: np.ndarray  # (16, 16)

    @classmethod
    def random(cls, rng: np.random.Generator) -> _Room:
        half_x, half_y = rng.uniform(6.3, 7.0), rng.uniform(6.3, 7.5)
        posters, lines = [], []
        for wall in range(4):
            half_len = half_y if wall < 2 else half_x
            items = []
            for _ in range(rng.integers(5, 10)):
                width, height = rng.uniform(0.4, 1.6), rng.uniform(0.3, 1.2)
                s0 = rng.uniform(-half_len, half_len - width)
                z0 = rng.uniform(0.5, 2.6 - height)
                items.append((s0, s0 + width, z0, z0 + height, rng.uniform(20, 235, 3),
                              int(rng.integers(3)), rng.uniform(4, 25)))
            if rng.random() < 0.6:  # a door
                s0 = rng.uniform(-half_len + 0.5, half_len - 1.5)
                items.append((s0, s0 + 0.9, 0.0, 2.05, rng.uniform(30, 120, 3), 0, 0.0))
            posters.append(items)
            lines.append([(True, 0.0, 0.12, rng.uniform(20, 90, 3))]  # skirting board
                         + [(bool(rng.integers(2)), rng.uniform(-half_len, half_len)
                             if rng.random() < 0.5 else rng.uniform(0.3, 2.8),
                             rng.uniform(0.01, 0.05), rng.uniform(0, 255, 3))
                            for _ in range(rng.integers(2, 6))])
        boxes, colours = [], []
        for _ in range(rng.integers(3, 7)):
            size = np.array([rng.uniform(0.4, 1.5), rng.uniform(0.3, 0.7), rng.uniform(0.4, 1.8)])
            wall = rng.integers(4)
            if wall < 2:  # against x = -+half_x: depth along x
                size = size[[1, 0, 2]]
                x = (-half_x + size[0] / 2) if wall == 0 else (half_x - size[0] / 2)
                centre = np.array([x, rng.uniform(-half_y + 1, half_y - 1), size[2] / 2])
            else:
                y = (-half_y + size[1] / 2) if wall == 2 else (half_y - size[1] / 2)
                centre = np.array([rng.uniform(-half_x + 1, half_x - 1), y, size[2] / 2])
            boxes.append([centre - size / 2, centre + size / 2])
            colours.append(rng.uniform(30, 220, 3))
        return cls(
            half_x_m=float(half_x), half_y_m=float(half_y), height_m=float(rng.uniform(2.9, 3.4)),
            tile_m=float(rng.uniform(0.3, 0.6)), floor_bgr=rng.uniform(60, 200, 3),
            wall_bgr=rng.uniform(120, 230, (4, 3)), posters=posters, lines=lines,
            boxes=np.array(boxes), box_bgr=np.array(colours), noise=_noise_image(rng),
            tile_jitter=rng.uniform(0.85, 1.15, (16, 16)),
        )

    def render(self, eye: np.ndarray, rays: np.ndarray) -> np.ndarray:
        """BGR float image of the empty room, shape (H, W, 3)."""
        h, w = rays.shape[:2]
        dist = np.full((h, w), np.inf)
        surface = np.full((h, w), -1, dtype=np.int64)  # 0-3 walls, 4 floor, 5 ceiling, 6+ box
        with np.errstate(divide="ignore", invalid="ignore"):
            planes = ((0, -self.half_x_m), (0, self.half_x_m), (1, -self.half_y_m),
                      (1, self.half_y_m), (2, 0.0), (2, self.height_m))
            for k, (axis, value) in enumerate(planes):
                s = (value - eye[axis]) / rays[..., axis]
                take = (s > 0) & (s < dist)
                dist[take], surface[take] = s[take], k
            for k, (lo, hi) in enumerate(self.boxes):
                s0, s1 = (lo - eye) / rays, (hi - eye) / rays
                near = np.minimum(s0, s1).max(axis=-1)
                far = np.maximum(s0, s1).min(axis=-1)
                take = (near < far) & (near > 0) & (near < dist)
                dist[take], surface[take] = near[take], 6 + k
        X = eye + dist[..., None] * rays
        image = np.zeros((h, w, 3))
        shade_wall = (0.78, 0.86, 0.72, 0.92)
        for k in range(4):
            m = surface == k
            s_coord = X[m][:, 1] if k < 2 else X[m][:, 0]
            image[m] = self._wall(k, s_coord, X[m][:, 2]) * shade_wall[k]
        m = surface == 4
        image[m] = self._floor(X[m][:, 0], X[m][:, 1])
        m = surface == 5
        image[m] = self._ceiling(X[m][:, 0], X[m][:, 1])
        for k in range(len(self.boxes)):
            m = surface == 6 + k
            lo, hi = self.boxes[k]
            Xm = X[m]
            face = np.argmin(np.minimum(np.abs(Xm - lo), np.abs(Xm - hi)), axis=1)
            rows = np.arange(face.size)
            tex = 1.0 + 0.15 * _sample(self.noise, Xm[rows, (face + 1) % 3],
                                       Xm[rows, (face + 2) % 3], 1.3)
            image[m] = self.box_bgr[k] * (np.array([0.75, 0.85, 1.0])[face] * tex)[:, None]
        return image

    def _floor(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        i = np.floor(x / self.tile_m).astype(np.int64)
        j = np.floor(y / self.tile_m).astype(np.int64)
        jitter = self.tile_jitter[i % 16, j % 16]
        fx, fy = x / self.tile_m - i, y / self.tile_m - j
        grout = np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) * self.tile_m < 0.008
        tex = jitter * (1.0 + 0.18 * _sample(self.noise, x, y, 2.1)) * np.where(grout, 0.55, 1.0)
        return self.floor_bgr * tex[:, None] * 0.95

    def _ceiling(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        fx, fy = np.mod(x, 1.2) / 1.2, np.mod(y, 1.2) / 1.2
        panel = (np.abs(fx - 0.5) < 0.25) & (np.abs(fy - 0.5) < 0.12)
        value = np.where(panel, 250.0, 200.0) * (1.0 + 0.05 * _sample(self.noise, x, y, 3.0))
        return np.repeat(value[:, None], 3, axis=1)

    def _wall(self, wall: int, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        colour = self.wall_bgr[wall] * (1.0 + 0.08 * _sample(self.noise, s, z, 1.7))[:, None]
        for s0, s1, z0, z1, bgr, pattern, freq in self.posters[wall]:
            m = (s >= s0) & (s <= s1) & (z >= z0) & (z <= z1)
            border = np.minimum(np.minimum(s[m] - s0, s1 - s[m]),
                                np.minimum(z[m] - z0, z1 - z[m])) < 0.025
            if pattern == 1:  # stripes
                inner = 0.75 + 0.25 * np.sign(np.sin(freq * (s[m] + 0.5 * z[m])))
            elif pattern == 2:  # a picture: coarse noise
                inner = 1.0 + 0.5 * _sample(self.noise, s[m] + s0, z[m], 0.8)
            else:
                inner = np.ones(np.count_nonzero(m))
            colour[m] = np.where(border[:, None], 0.35 * bgr, bgr * inner[:, None])
        for horizontal, position, width, bgr in self.lines[wall]:
            coord = z if horizontal else s
            m = np.abs(coord - position - width / 2) <= width / 2
            colour[m] = bgr
        return colour


def room_background(camera: Camera, rng: np.random.Generator, rays: np.ndarray | None = None
                    ) -> np.ndarray:
    """The empty room seen by a camera (ray cast, no sensor noise).

    A box room of about 13 x 14 x 3 m centred at the origin: a tiled floor (z = 0), walls with
    posters, a door, skirting boards and lines, furniture against the walls (outside a radius of
    5 m from the origin, so it never hides the capture volume), a ceiling with light panels.

    Parameters
    ----------
    camera : Camera
    rng : numpy.random.Generator
        Draws the room; generators in the same state give the same room, so give every camera of a
        rig one in the same state.
    rays : ndarray of shape (H, W, 3), optional
        :func:`pixel_rays` of the camera.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        BGR image.
    """
    rays = pixel_rays(camera) if rays is None else rays
    image = _Room.random(rng).render(camera.centre, rays)
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------------- sequences
def synthesize_from_joints(out, joints: np.ndarray, fps: float, cameras: list[Camera], seed: int,
                           stature_m: float | None = None, progress: bool = False,
                           image_format: str = "png") -> Path:
    """Render a 15-joint motion with the synthetic subject and write a sequence folder.

    Parameters
    ----------
    out : str or Path
        Sequence folder to create (must not exist or be empty).
    joints : ndarray of shape (T, 15, 3)
        Joint positions, metres, Z-up world, floor at z = 0 (DESIGN.md order).
    fps : float
    cameras : list of Camera
    seed : int
        Draws the subject's appearance, the room and the sensor noise.
    stature_m : float, optional
        The subject's height; measured from the joints when omitted.
    progress : bool
        Show a progress bar.
    image_format : str
        ``png`` (default) or another format of :func:`write_sequence`.

    Returns
    -------
    Path
        The sequence folder; sequence.toml's ``[body]`` holds only ``stature_m``.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (len(JOINT_NAMES), 3):
        raise ValueError(f"joints must have shape (T, 15, 3), got {joints.shape}")
    if not np.all(np.isfinite(joints)):
        raise ValueError("joints contain non-finite values")
    cameras = list(cameras)
    if not cameras:
        raise ValueError("synthesize_from_joints needs at least one camera")
    if stature_m is None:
        stature_m = BodyShape.from_joints(joints).stature_m
    rng = np.random.default_rng(seed)
    subject = SubjectAppearance.random(rng, stature_m)
    room_seed = int(rng.integers(2**63))
    rays = [pixel_rays(cam) for cam in cameras]
    backgrounds = [room_background(cam, np.random.default_rng(room_seed), r)
                   for cam, r in zip(cameras, rays, strict=True)]

    def frames():
        steps = range(joints.shape[0])
        if progress:
            steps = tqdm(steps, desc="rendering", unit="frame")
        for t in steps:
            yield [sensor_effects(render_frame(joints[t], cam, subject, bg, r), rng)
                   for cam, bg, r in zip(cameras, backgrounds, rays, strict=True)]

    groundtruth = GroundTruth(joints, np.ones(joints.shape[0], dtype=bool))
    return write_sequence(out, cameras, frames(), groundtruth=groundtruth, fps=fps,
                          body={"stature_m": round(float(stature_m), 4)},
                          image_format=image_format)


def synthesize(out, n_frames: int = 100, n_cameras: int = 3, seed: int = 0, fps: float = 60.0,
               distortion: bool = False, size: tuple[int, int] = (640, 480),
               progress: bool = False) -> Path:
    """A synthetic walking sequence, fully determined by the seed.

    The gait (:func:`eetrack.datasets.gait.walking_poses`) and the subject's looks are drawn from
    ``np.random.default_rng(seed)``, rendered into :func:`default_cameras` and written with the
    ground-truth joints.

    Parameters
    ----------
    out : str or Path
        Sequence folder to create.
    n_frames, n_cameras, seed : int
    fps : float
    distortion : bool
        HumanEva-like lens distortion.
    size : tuple of int
        Image ``(width, height)``.
    progress : bool

    Returns
    -------
    Path
    """
    rng = np.random.default_rng(seed)
    params = GaitParameters.random(rng)
    poses, shape = walking_poses(params, n_frames, fps, rng)
    joints = forward_kinematics(poses, shape)
    cameras = default_cameras(n_cameras, distortion=distortion, size=size)
    return synthesize_from_joints(out, joints, fps, cameras, seed=int(rng.integers(2**63)),
                                  stature_m=params.stature_m, progress=progress)


def centre_walk(joints: np.ndarray, fps: float, radius_m: float = 1.3) -> np.ndarray:
    """A mocap walk moved into the capture volume of :func:`default_cameras`.

    The longest piece without discontinuities (:func:`eetrack.datasets.mocap.split_at_jumps`) is
    shifted horizontally so that the middle of its pelvis path lies at the origin, then cut to the
    longest run of frames whose pelvis stays within ``radius_m`` of the origin (the default
    cameras see the whole body there; a 4 m straight walk keeps its middle 2.6 m).

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        Metres, Z up, floor at z = 0.
    fps : float
    radius_m : float

    Returns
    -------
    ndarray of shape (T', 15, 3)
    """
    piece = max(split_at_jumps(joints, fps), key=len)
    pelvis = piece[:, JOINT_NAMES.index("pelvis"), :2]
    centre = 0.5 * (pelvis.min(axis=0) + pelvis.max(axis=0))
    moved = piece - np.array([centre[0], centre[1], 0.0])
    inside = np.linalg.norm(pelvis - centre, axis=1) <= radius_m
    edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(int), [0]])))
    starts, stops = edges[::2], edges[1::2]
    if len(starts) == 0 or (stops - starts).max() < 2:
        raise ValueError(f"the motion never comes within {radius_m} m of its path's centre")
    best = int(np.argmax(stops - starts))
    return moved[starts[best]:stops[best]]


def synthesize_from_mocap(out, motion, n_frames: int | None = None, n_cameras: int = 3,
                          seed: int = 0, fps: float = 60.0, distortion: bool = False,
                          size: tuple[int, int] = (640, 480), joint_map=None,
                          progress: bool = False) -> Path:
    """A synthetic sequence driven by a BVH file (``eetrack synth --motion FILE.bvh``).

    The mocap is read as 15 joints (:func:`eetrack.datasets.mocap.load_mocap`, feet put on the
    floor), resampled to ``fps``, moved into the capture volume (:func:`centre_walk`) and rendered
    with the synthetic subject, room and cameras of :func:`synthesize`.

    Parameters
    ----------
    motion : str or Path
        A ``.bvh`` file.
    n_frames : int, optional
        Keep at most this many frames (default: all that stay in the capture volume).
    joint_map : str or Path, optional
        A joint map TOML for skeletons with unknown joint names.
    """
    clip = load_mocap(motion, joint_map=joint_map, fps=fps, floor=True)
    joints = centre_walk(clip.joints, clip.fps)[:n_frames]
    cameras = default_cameras(n_cameras, distortion=distortion, size=size)
    return synthesize_from_joints(out, joints, clip.fps, cameras, seed=seed, progress=progress)
