"""Plausibility checks of a sequence folder: a person, in these units, seen by these cameras.

:meth:`eetrack.io.sequence.SequenceFolder.open` runs these checks, so that a mistake in the input
stops every command with one message naming the file, instead of a run that tracks nothing:

- ``sequence.toml [body]`` (:func:`check_body`): ``stature_m`` a number in the human range
  :data:`STATURE_RANGE_M`, ``radii`` and ``lengths`` tables of known parts with positive numbers.
- The ground truth's first valid frame (:func:`check_groundtruth`), where there is ground truth:
  a body in the joint order of docs/conventions.md (the head above the ankles, the pelvis between
  the hips), of human size (the stature of
  :meth:`eetrack.geometry.body.BodyShape.from_joints`; a wrong ``units`` gives a 1.7 km or a
  1.7 cm person) and seen by the cameras: in front of every camera (a subject behind one means a
  wrong calibration) and inside at least one image. A camera that sees the subject only with its
  extrinsics inverted (camera to world instead of world to camera, the most common calibration
  mistake) is named as such.

- The rig (:func:`check_rig`, run by every tracking run before its detection): camera centres
  within :data:`MAX_RIG_M` of each other, which translations in millimetres read as metres fail.

Errors are for input that cannot be right (a subject lying horizontally is the Y-up world of a
wrong ``up_axis``); warnings where the user may be right (a subject leaning far, a camera that
does not see the subject at the start, a ``[body] stature_m`` far from the measured one).
"""

from __future__ import annotations

import math
import numbers
import warnings
from pathlib import Path

import numpy as np

from eetrack.geometry.body import LENGTH_NAMES, PART_NAMES, BodyShape, J
from eetrack.geometry.cameras import Camera
from eetrack.io.frame_sources import SequenceError

__all__ = ["BODY_KEYS", "STATURE_RANGE_M", "UNITS_M", "check_body", "check_groundtruth",
           "check_rig", "check_views"]

#: ``sequence.toml units``: metres per unit
UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}

#: the statures (metres) that a person can have
STATURE_RANGE_M = (0.5, 2.5)
#: keys of ``sequence.toml [body]`` (``measurements_mm``: HumanEva's, kept for reference)
BODY_KEYS = ("stature_m", "radii", "lengths", "measurements_mm")
#: a head-to-ankles axis further than this from the vertical (degrees) leans: a warning
LEANING_DEG = 45.0
#: further than this it lies horizontally: the Y-up world of a wrong up_axis, an error
LYING_DEG = 80.0
#: the pelvis lies between the hips: further from their midpoint than this part of the stature
#: is another joint order
PELVIS_OFFSET = 0.1
#: a [body] stature_m this many times the measured one (or its inverse) is worth a warning
STATURE_MISMATCH = 1.25
#: camera centres farther apart, or from the world's origin, than this (metres) are a
#: calibration in other units
MAX_RIG_M = 500.0


def _positive(value) -> bool:
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0)


def check_body(body: dict, path: Path) -> dict:
    """Check the ``[body]`` table of ``sequence.toml``.

    Parameters
    ----------
    body : dict
    path : Path
        ``sequence.toml``, for the messages.

    Returns
    -------
    dict
        ``body`` unchanged.

    Raises
    ------
    SequenceError
        Naming the key, for a stature that is not a number in :data:`STATURE_RANGE_M`, or radii
        and lengths that are not tables of known parts with positive numbers.
    """
    unknown = sorted(set(body) - set(BODY_KEYS))
    if unknown:
        warnings.warn(f"{path}: unknown keys {unknown} in [body] ignored (known: "
                      f"{list(BODY_KEYS)})", stacklevel=4)
    if "stature_m" in body:
        stature = body["stature_m"]
        lo, hi = STATURE_RANGE_M
        if not _positive(stature) or not lo <= stature <= hi:
            raise SequenceError(f"{path}: [body] stature_m must be the subject's height in "
                                f"metres, a number in [{lo}, {hi}], got {stature!r}")
    for key, known, size in (("radii", PART_NAMES, 2), ("lengths", LENGTH_NAMES, 1)):
        table = body.get(key, {})
        if not isinstance(table, dict):
            raise SequenceError(f"{path}: [body] {key} must be a table ([body.{key}]), got "
                                f"{table!r}")
        for name, value in table.items():
            if name not in known:
                raise SequenceError(f"{path}: [body.{key}] {name}: unknown, known: "
                                    f"{list(known)}")
            values = value if isinstance(value, list) else [value]
            if len(values) != size or not all(_positive(v) and v < 2 for v in values):
                wanted = ("[proximal, distal], two positive numbers" if size == 2 else
                          "a positive number")
                raise SequenceError(f"{path}: [body.{key}] {name} must be {wanted} of metres "
                                    f"(< 2), got {value!r}")
    return body


def check_groundtruth(groundtruth, cameras: list[Camera], folder: Path, units: str,
                      body: dict) -> None:
    """Check that the ground truth's first valid frame is a person the cameras see.

    Parameters
    ----------
    groundtruth : eetrack.io.sequence.GroundTruth
        Metres, Z-up world.
    cameras : list of Camera
    folder : Path
        The sequence folder (messages name its ``groundtruth.npz`` and ``calibration.toml``).
    units : str
        ``sequence.toml units``, for the messages.
    body : dict
        The checked ``[body]`` table.

    Raises
    ------
    SequenceError
        For joints in another order, a subject of inhuman size, behind a camera, or outside
        every image.
    """
    valid = np.flatnonzero(groundtruth.valid)
    where = folder / "groundtruth.npz"
    if valid.size == 0:
        warnings.warn(f"{where}: no frame is valid (all false or not finite): there is nothing "
                      "to start from or to evaluate against", stacklevel=3)
        return
    t = int(valid[0])
    joints = groundtruth.joints[t]
    try:
        shape = BodyShape.from_joints(joints)
    except ValueError as err:
        raise SequenceError(f"{where}: frame {t}: {err} (two joints at one place?)") from None
    _check_anatomy(joints, shape.stature_m, f"{where}: frame {t}")
    _check_stature(shape.stature_m, units, body, f"{where}: frame {t}")
    check_views(joints, cameras, folder / "calibration.toml", t)


def _check_anatomy(joints: np.ndarray, stature: float, where: str) -> None:
    """The joint order of docs/conventions.md and an up axis that is up."""
    head, ankles = joints[J["head"]], joints[[J["l_ankle"], J["r_ankle"]]]
    hips = 0.5 * (joints[J["l_hip"]] + joints[J["r_hip"]])
    offset = np.linalg.norm(joints[J["pelvis"]] - hips)
    if offset > PELVIS_OFFSET * stature:
        raise SequenceError(f"{where}: the pelvis is {offset:.2f} m from the midpoint of the "
                            "hips (it lies between them): the joints are not in the order of "
                            "docs/conventions.md (see joint_names)")
    if head[2] < ankles[:, 2].min():
        raise SequenceError(f"{where}: the head is below the ankles (Z up): joints in another "
                            "order than docs/conventions.md, or sequence.toml's up_axis is wrong")
    axis = head - ankles.mean(axis=0)
    tilt = np.degrees(np.arccos(np.clip(axis[2] / max(np.linalg.norm(axis), 1e-12), -1, 1)))
    up_axis = 'sequence.toml\'s up_axis is wrong (up_axis = "y" for a Y-up world)'
    if tilt > LYING_DEG:
        raise SequenceError(f"{where}: the subject lies horizontally (head-to-ankles {tilt:.0f} "
                            f"degrees from the vertical, Z up): {up_axis}, or the joints are not "
                            "in the order of docs/conventions.md")
    if tilt > LEANING_DEG:
        warnings.warn(f"{where}: the subject leans {tilt:.0f} degrees from the vertical "
                      f"(head-to-ankles, Z up); if they stand upright, {up_axis}", stacklevel=4)


def _check_stature(stature: float, units: str, body: dict, where: str) -> None:
    """A stature in :data:`STATURE_RANGE_M`, with the units that would fix it."""
    lo, hi = STATURE_RANGE_M
    if not lo <= stature <= hi:
        in_file = stature / UNITS_M[units]
        fits = [u for u, s in UNITS_M.items() if u != units and lo <= in_file * s <= hi]
        hint = (f'with units = "{fits[0]}" in sequence.toml (not "{units}") it would be '
                f"{in_file * UNITS_M[fits[0]]:.2f} m" if fits else
                f'check sequence.toml\'s units (units = "{units}") and the joint order')
        raise SequenceError(f"{where}: the subject is {stature:.3g} m tall (from the segment "
                            f"lengths; a person is {lo}-{hi} m): {hint}")
    given = body.get("stature_m")
    if given is not None and not 1 / STATURE_MISMATCH <= given / stature <= STATURE_MISMATCH:
        warnings.warn(f"{where}: the ground truth measures {stature:.2f} m but sequence.toml "
                      f"[body] stature_m = {given} (used to size the body's radii)",
                      stacklevel=4)


def check_views(joints: np.ndarray, cameras: list[Camera], calibration: Path, t: int,
                what: str = "the ground truth") -> None:
    """The subject in front of every camera and inside at least one image.

    ``joints`` (15, 3) are frame ``t`` of ``what``; raises :class:`SequenceError` (naming
    ``calibration``), or warns of a camera that does not see them.
    """
    inverted, unseen = [], []
    for cam in cameras:
        if _sees(cam, joints):
            continue
        flipped = Camera(cam.name, cam.size, cam.K, cam.dist, cam.R.T, -cam.R.T @ cam.t)
        if _sees(flipped, joints):
            inverted.append(cam.name)
            continue
        depth = cam.world_to_camera(joints.mean(axis=0))[2]
        if depth <= 0:
            raise SequenceError(f"{calibration}: camera {cam.name!r} has the subject behind it "
                                f"(depth {depth:.2f} m at frame {t} of {what}): its "
                                "rotation or translation is wrong (world to camera, "
                                "x_cam = R X + t)")
        unseen.append(cam.name)
    if inverted:
        raise SequenceError(f"{calibration}: camera(s) {inverted} see the subject only with "
                            "inverted extrinsics: rotation and translation must map world to "
                            "camera (x_cam = R X + t), these look like camera to world")
    if len(unseen) == len(cameras):
        raise SequenceError(f"{calibration}: at frame {t} no joint of {what} lies in any "
                            f"camera's image: the calibration and {what} are not in the same "
                            "world frame or units")
    if unseen:
        warnings.warn(f"{calibration}: camera(s) {unseen} do not see the subject at frame {t} "
                      f"of {what}", stacklevel=4)


def check_rig(cameras: list[Camera], calibration: Path) -> None:
    """Raise :class:`SequenceError` for cameras over :data:`MAX_RIG_M` apart or from the origin."""
    centres = np.array([cam.centre for cam in cameras])
    far = max(float(np.ptp(centres, axis=0).max()), float(np.linalg.norm(centres, axis=1).max()))
    if far > MAX_RIG_M:
        raise SequenceError(f"{calibration}: cameras {far:,.0f} m apart or from the origin: the "
                            "translations are not in the units of sequence.toml (millimetres "
                            "for metres?)")


def _sees(camera: Camera, joints: np.ndarray) -> bool:
    """Whether a joint lies in front of the camera and inside its image."""
    pixels, depth = camera.project(joints, return_depth=True)
    return bool(np.any((depth > 0) & camera.in_image(pixels)))
