"""The actor's measurements (§3): the Vicon subject file ``.mp`` and the body sizes from it.

Section numbers (§) refer to ``docs/humaneva-format.md``. ``<subject>.mp`` holds
``$Name = value`` lines (mm; HeadOffset in degrees, :func:`read_measurements`), looked up by name
as the official code does (:func:`lookup_measurement`). ``r``, the torso radius that tilts the
torso of the pose (:func:`torso_radius_m`), comes from ``Static.mat`` as officially; without it,
from the dynamic trial (rows with both shoulder markers). :func:`body_radii_m` gives the radii of
eetrack's cones from the measurements, ``r`` and the markers.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from eetrack.datasets.humaneva.layout import HumanEvaError, require_file
from eetrack.datasets.humaneva.mocap import Mocap, is_missing
from eetrack.geometry.body import REFERENCE_RADII_M

__all__ = ["body_radii_m", "lookup_measurement", "read_measurements", "torso_radius_m"]

MARKER_RADIUS_M = 0.007  # half the 14 mm marker
#: .mp parameters the official code requires (mm; HeadOffset in degrees)
REQUIRED_MEASUREMENTS = ("LKneeWidth", "RKneeWidth", "LAnkleWidth", "RAnkleWidth",
                         "LShoulderOffset", "RShoulderOffset", "LElbowWidth", "RElbowWidth",
                         "LWristWidth", "RWristWidth", "HeadOffset")
_MP_LINE = re.compile(r"\$?\s*([A-Za-z_][\w]*)\s*=\s*(\S+)")


def read_measurements(path) -> dict[str, float]:
    """Read a Vicon subject file ``.mp`` (``$Name = value`` lines, §3).

    Returns
    -------
    dict of str to float
        As written (mm; HeadOffset in degrees), in file order.

    Raises
    ------
    HumanEvaError
        A line that is not ``$Name = number``, or a missing required parameter
        (:data:`REQUIRED_MEASUREMENTS`).
    """
    path = require_file(Path(path), "actor measurements")
    values = {}
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        match = _MP_LINE.fullmatch(line.strip())
        try:
            values[match[1]] = float(match[2])
        except (TypeError, ValueError):
            raise HumanEvaError(
                f"{path}:{number}: expected '$Name = number', got {line!r}") from None
    missing = [n for n in REQUIRED_MEASUREMENTS if lookup_measurement(values, n) is None]
    if missing:
        raise HumanEvaError(f"{path}: missing parameter(s) {missing}")
    return values


def lookup_measurement(values: Mapping[str, float], name: str) -> float | None:
    """The official lookup: the first parameter whose name contains ``name`` or is in it."""
    for key, value in values.items():
        if name in key or key in name:
            return value
    return None


def torso_radius_m(mocap: Mocap, skip_missing: bool = False) -> float:
    """The torso radius ``r = mean |LSHO - RSHO| / 2 - 7 mm`` (§3).

    Parameters
    ----------
    mocap : Mocap
        The static trial (official) or, without one, the dynamic trial.
    skip_missing : bool
        Leave out rows where a shoulder marker is missing (the official value, from the static
        trial, keeps them).

    Returns
    -------
    float
        Metres.
    """
    left = mocap.markers[:, mocap.column("LSHO")]
    right = mocap.markers[:, mocap.column("RSHO")]
    keep = ~(is_missing(left) | is_missing(right)) if skip_missing else np.ones(len(left), bool)
    if not keep.any():
        raise HumanEvaError(f"{mocap.path}: LSHO/RSHO are missing in every row")
    return float(np.linalg.norm(left - right, axis=-1)[keep].mean() / 2.0 - MARKER_RADIUS_M)


def body_radii_m(shape_mocap: Mocap, measurements: Mapping[str, float], torso_radius: float
                 ) -> dict[str, tuple[float, float]]:
    """Cone radii of eetrack's body parts from the actor's measurements (HumanEva's cone model).

    HumanEva's visualisation cones (§3), mm -> m, per eetrack part (proximal, distal):

    * thigh: ``(r + 7 mm) / 2`` at the hip, ``KneeWidth / 2`` at the knee;
    * shin: ``KneeWidth / 2``, ``AnkleWidth / 2``;
    * upper arm: ``ShoulderOffset``, ``ElbowWidth / 2``;
    * forearm: ``ElbowWidth / 2``, ``WristWidth / 2``;
    * torso: HumanEva's torso is elliptical, half-width ``r`` and half-depth ``r s`` with
      ``s = |STRN - T10| / (2 r)``; eetrack's cones are circular, so both ends get the mean
      ``r (1 + s) / 2`` of the two semi-axes;
    * head: HumanEva's head radius ``|LBHD - RFHD| / 2`` at the top; the neck end keeps eetrack's
      reference neck-to-head ratio (:data:`eetrack.geometry.body.REFERENCE_RADII_M`).

    Marker distances are means over the rows of ``shape_mocap`` where both markers exist.

    Parameters
    ----------
    shape_mocap : Mocap
        The static trial (else the dynamic one).
    measurements : mapping of str to float
        The ``.mp`` parameters (mm).
    torso_radius : float
        ``r``, metres.

    Returns
    -------
    dict of str to (float, float)
        Metres, keys of :data:`eetrack.geometry.body.PART_NAMES`.
    """
    def mm(name: str) -> float:
        return lookup_measurement(measurements, name) / 1000.0

    def distance(a: str, b: str) -> float:
        pa = shape_mocap.markers[:, shape_mocap.column(a)]
        pb = shape_mocap.markers[:, shape_mocap.column(b)]
        keep = ~(is_missing(pa) | is_missing(pb))
        if not keep.any():
            raise HumanEvaError(f"{shape_mocap.path}: {a}/{b} are missing in every row")
        return float(np.linalg.norm(pa - pb, axis=-1)[keep].mean())

    torso = torso_radius * (1.0 + distance("STRN", "T10") / (2.0 * torso_radius)) / 2.0
    head = distance("LBHD", "RFHD") / 2.0
    neck_ratio = REFERENCE_RADII_M["head"][0] / REFERENCE_RADII_M["head"][1]
    radii = {"torso": (torso, torso), "head": (neck_ratio * head, head)}
    for side, s in (("l", "L"), ("r", "R")):
        knee, ankle = mm(f"{s}KneeWidth") / 2.0, mm(f"{s}AnkleWidth") / 2.0
        elbow, wrist = mm(f"{s}ElbowWidth") / 2.0, mm(f"{s}WristWidth") / 2.0
        radii[f"{side}_thigh"] = ((torso_radius + MARKER_RADIUS_M) / 2.0, knee)
        radii[f"{side}_shin"] = (knee, ankle)
        radii[f"{side}_upperarm"] = (mm(f"{s}ShoulderOffset"), elbow)
        radii[f"{side}_forearm"] = (elbow, wrist)
    bad = {k: v for k, v in radii.items() if not all(np.isfinite(r) and r > 0 for r in v)}
    if bad:
        raise HumanEvaError(f"{shape_mocap.path}: non-positive body radii {bad} from the "
                            "measurements")
    return radii
