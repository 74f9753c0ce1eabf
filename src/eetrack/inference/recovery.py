"""Noticing that the subject is lost, and finding it again from the keypoints.

A particle filter that has lost the subject cannot find it again by itself: its particles sit
where the likelihood has a local maximum (the lab's edges, the other leg) and the diffusion of one
frame is far smaller than the error. The triangulated keypoints
(:mod:`eetrack.observation.keypoints.triangulation`) are an independent estimate of the joints in
every frame
they cover, so they give both a health measure and a way back:

- health: :func:`disagreement_mm`, the mean distance between the tracker's joints and the
  triangulated ones (over the joints triangulated in the frame, at least ``min_joints``);
- when it exceeds ``lost_mm`` the frame is marked lost, the ``reseed_fraction`` lightest pose
  particles restart at the keypoint solution (:func:`reseed`: the state fitted to the triangulated
  joints, the missing ones completed from the estimate) and the frame is filtered again; the
  frames where this happened are listed in ``report.json``. The fitted root yaw lies in
  (-pi, pi], the filter's is continuous (a subject walking round a circle turns past pi): the
  restart's yaw is moved by whole turns to the heaviest particle's, or the weighted mean of the
  two groups of particles would be the body turned round.

A frame without keypoints (every camera black, the subject out of view) has no health measure: the
filter coasts on its dynamics until the keypoints return.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eetrack.config.configfile import check_fields
from eetrack.geometry.body import DOF_INDEX

__all__ = ["RecoveryConfig", "disagreement_mm", "reseed"]


@dataclass(frozen=True)
class RecoveryConfig:
    """When the subject counts as lost, and how much of the filter restarts.

    Attributes
    ----------
    enabled : bool
        Check the health and recover (needs 2D keypoints).
    lost_mm : float
        Mean joint disagreement with the triangulated keypoints above which the subject is lost.
    min_joints : int
        Triangulated joints a frame needs to be judged (and to recover from).
    reseed_fraction : float
        Fraction of the pose particles that restart at the keypoint solution, in (0, 1].
    """

    enabled: bool = True
    lost_mm: float = 60.0
    min_joints: int = 8
    reseed_fraction: float = 0.5

    def __post_init__(self):
        check_fields(self, positive=("lost_mm", "reseed_fraction"), counts=("min_joints",))
        if self.min_joints > 15:
            raise ValueError(f"min_joints must be in 1..15, got {self.min_joints}")
        if self.reseed_fraction > 1:
            raise ValueError(f"reseed_fraction must be in (0, 1], got {self.reseed_fraction}")


def disagreement_mm(joints: np.ndarray, triangulated: np.ndarray, min_joints: int) -> float:
    """Mean distance (mm) between estimated and triangulated joints; NaN if too few of the latter.

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
    triangulated : ndarray of shape (15, 3)
        NaN where a joint was not triangulated.
    min_joints : int
    """
    d = np.linalg.norm(np.asarray(joints) - np.asarray(triangulated), axis=-1)
    d = d[np.isfinite(d)]
    return float(1000.0 * d.mean()) if d.size >= min_joints else float("nan")


def reseed(particles: np.ndarray, logw: np.ndarray, state: np.ndarray, fraction: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """Restart the lightest particles at a state; weights become uniform.

    Parameters
    ----------
    particles : ndarray of shape (P, D)
    logw : ndarray of shape (P,)
    state : ndarray of shape (D,)
        Its root yaw (entry ``DOF_INDEX["root_yaw"]`` of the pose and of the motion prior's
        state) is moved by whole turns to the heaviest particle's.
    fraction : float
        Fraction of the particles that restart (at least one).

    Returns
    -------
    particles : ndarray of shape (P, D)
    logw : ndarray of shape (P,)
    """
    P = particles.shape[0]
    k = max(1, round(fraction * P))
    out = np.array(particles, dtype=np.float64)
    state = np.array(state, dtype=np.float64)
    yaw = DOF_INDEX["root_yaw"]
    reference = out[int(np.argmax(logw)), yaw]
    state[yaw] = reference + (state[yaw] - reference + np.pi) % (2 * np.pi) - np.pi
    out[np.argsort(logw, kind="stable")[:k]] = state
    return out, np.full(P, -np.log(P))
