"""HumanEva-I's 20 end points as eetrack's 15 joints, and HumanEva's official error (§7).

Section numbers (§) refer to ``../shared/humaneva/FORMAT.md``. eetrack's 15 joints
(docs/conventions.md) are HumanEva's common 15 joints in the same order; :data:`JOINT_ENDPOINTS`
names the end points averaged into each one (:func:`joints_from_endpoints`;
:func:`endpoints_from_joints` goes back, putting every end point at its joint).
:func:`official_error_mm` is ``@body_pose/error.m`` and ``error_rel.m`` on the end points.
"""

from __future__ import annotations

import numpy as np

from eetrack.geometry.body import JOINT_NAMES

__all__ = [
    "ENDPOINT_NAMES",
    "JOINT_ENDPOINTS",
    "endpoints_from_joints",
    "joints_from_endpoints",
    "official_error_mm",
]

#: the 20 end points of HumanEva's body_pose, in VideoPose3D's 20-joint order
ENDPOINT_NAMES = (
    "torsoDistal", "torsoProximal", "headProximal",
    "upperLArmProximal", "upperLArmDistal", "lowerLArmProximal", "lowerLArmDistal",
    "upperRArmProximal", "upperRArmDistal", "lowerRArmProximal", "lowerRArmDistal",
    "upperLLegProximal", "upperLLegDistal", "lowerLLegProximal", "lowerLLegDistal",
    "upperRLegProximal", "upperRLegDistal", "lowerRLegProximal", "lowerRLegDistal",
    "headDistal",
)
_E = {name: i for i, name in enumerate(ENDPOINT_NAMES)}
#: eetrack joint -> HumanEva end points averaged into it (§7; same order as HumanEva's 15)
JOINT_ENDPOINTS: dict[str, tuple[str, ...]] = {
    "pelvis": ("torsoDistal",),
    "thorax": ("torsoProximal", "headProximal"),
    "l_shoulder": ("upperLArmProximal",),
    "l_elbow": ("upperLArmDistal", "lowerLArmProximal"),
    "l_wrist": ("lowerLArmDistal",),
    "r_shoulder": ("upperRArmProximal",),
    "r_elbow": ("upperRArmDistal", "lowerRArmProximal"),
    "r_wrist": ("lowerRArmDistal",),
    "l_hip": ("upperLLegProximal",),
    "l_knee": ("upperLLegDistal", "lowerLLegProximal"),
    "l_ankle": ("lowerLLegDistal",),
    "r_hip": ("upperRLegProximal",),
    "r_knee": ("upperRLegDistal", "lowerRLegProximal"),
    "r_ankle": ("lowerRLegDistal",),
    "head": ("headDistal",),
}
assert tuple(JOINT_ENDPOINTS) == JOINT_NAMES
#: error_rel's terms (§7): head labels swapped, no pelvis term
_RELATIVE_TERMS = {**{k: v for k, v in JOINT_ENDPOINTS.items() if k != "pelvis"},
                   "thorax": ("torsoProximal", "headDistal"), "head": ("headProximal",)}


def joints_from_endpoints(endpoints: np.ndarray) -> np.ndarray:
    """Eetrack's 15 joints from HumanEva's 20 end points (:data:`JOINT_ENDPOINTS`).

    Parameters
    ----------
    endpoints : ndarray of shape (T, 20, 3)

    Returns
    -------
    ndarray of shape (T, 15, 3)
        :data:`eetrack.geometry.body.JOINT_NAMES` order.
    """
    endpoints = _check_endpoints(endpoints, "endpoints")
    return np.stack([endpoints[:, [_E[e] for e in ends]].mean(axis=1)
                     for ends in JOINT_ENDPOINTS.values()], axis=1)


def endpoints_from_joints(joints: np.ndarray) -> np.ndarray:
    """The 20 end points of a 15-joint pose, each at its joint (for :func:`official_error_mm`).

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)

    Returns
    -------
    ndarray of shape (T, 20, 3)
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (len(JOINT_NAMES), 3):
        raise ValueError(f"joints must have shape (T, 15, 3), got {joints.shape}")
    out = np.empty((joints.shape[0], len(ENDPOINT_NAMES), 3))
    for j, ends in enumerate(JOINT_ENDPOINTS.values()):
        out[:, [_E[e] for e in ends]] = joints[:, j:j + 1]
    return out


def _check_endpoints(value, name: str) -> np.ndarray:
    value = np.asarray(value, dtype=np.float64)
    if value.ndim != 3 or value.shape[1:] != (len(ENDPOINT_NAMES), 3):
        raise ValueError(f"{name} must have shape (T, 20, 3), got {value.shape}")
    return value


def official_error_mm(estimate: np.ndarray, truth: np.ndarray, relative: bool = False
                      ) -> np.ndarray:
    """HumanEva's official per-frame error (``@body_pose/error.m`` / ``error_rel.m``, §7).

    The mean of 15 terms, one per joint: the distance of the joint's end point, or for the
    thorax, elbows and knees the mean of the *distances* of its two end points; a two-point term
    whose distances are both exactly 0 is dropped (the official ``any`` test). With ``relative``
    every point is taken relative to its pose's torsoDistal, the pelvis term is left out and, as
    in ``error_rel``, the thorax term pairs torsoProximal with headDistal and the head term uses
    headProximal.

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, 20, 3)
        End points in metres, :data:`ENDPOINT_NAMES` order (see :func:`endpoints_from_joints`).
    relative : bool

    Returns
    -------
    ndarray of shape (T,)
        Millimetres.
    """
    estimate = _check_endpoints(estimate, "estimate")
    truth = _check_endpoints(truth, "truth")
    if estimate.shape != truth.shape:
        raise ValueError(f"estimate {estimate.shape} and truth {truth.shape} differ in shape")
    if relative:
        origin = _E["torsoDistal"]
        estimate = estimate - estimate[:, origin:origin + 1]
        truth = truth - truth[:, origin:origin + 1]
    distance = 1000.0 * np.linalg.norm(estimate - truth, axis=-1)  # (T, 20)
    terms = _RELATIVE_TERMS if relative else JOINT_ENDPOINTS
    total, count = np.zeros(len(distance)), np.zeros(len(distance))
    for ends in terms.values():
        d = distance[:, [_E[e] for e in ends]]
        keep = np.ones(len(d), bool) if len(ends) == 1 else np.any(d != 0.0, axis=1)
        total += np.where(keep, d.mean(axis=1), 0.0)
        count += keep
    return total / count
