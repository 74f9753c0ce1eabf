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
  two groups of particles would be the body turned round;
- a limb can be lost alone (a detection glitch pulls an arm away and the filter stays there
  while the keypoints are right again, the whole body's mean disagreement still under
  ``lost_mm``): where a limb's elbow and wrist (knee and ankle) lie on average farther than
  ``limb_mm`` from the triangulated ones (:func:`far_limbs`) in ``limb_frames`` consecutive
  frames (:func:`limbs_to_restart`: a detection glitch of one frame is not followed), the
  lightest particles restart that limb only (its shoulder's and elbow's, or hip's and knee's,
  pose entries at the keypoint solution's; the rest of each particle is kept) and the frame is
  filtered again. It needs the pose as the state (no motion prior) and ``limb_cameras``
  cameras: with two, a limb's triangulation is as often its mirror image, which fits both
  views as well.

A frame without keypoints (every camera black, the subject out of view) has no health measure: the
filter coasts on its dynamics until the keypoints return.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eetrack.config.configfile import check_fields
from eetrack.geometry.body import DOF_INDEX, DOFS, JOINT_NAMES, N_ROOT, PART_JOINTS
from eetrack.geometry.limbs import LIMB_JOINTS, LIMB_NAMES, LIMB_PARENT_INDEX

__all__ = ["LIMBS", "RecoveryConfig", "disagreement_mm", "far_limbs", "limbs_to_restart",
           "reseed"]


def _moving_entries(limb: int) -> np.ndarray:
    """Pose entries of the rotations that move limb ``limb``'s joints: its parent's and its own."""
    rotations = {JOINT_NAMES[PART_JOINTS[LIMB_PARENT_INDEX[limb], 0]],
                 JOINT_NAMES[LIMB_JOINTS[limb, 0]]}
    return np.array([N_ROOT + i for i, dof in enumerate(DOFS) if dof[1] in rotations])


#: the limbs that restart alone, those of ``ee``'s limb filters (:data:`eetrack.geometry.limbs.
#: LIMB_NAMES`: forearms and shins): name -> (the two joints that judge it, elbow and wrist or
#: knee and ankle; the pose entries that move them, the shoulder's and elbow's or the hip's
#: and knee's)
LIMBS = {name: (LIMB_JOINTS[i], _moving_entries(i)) for i, name in enumerate(LIMB_NAMES)}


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
    limbs : bool
        Also restart a limb lost alone (module docstring).
    limb_mm : float
        Mean disagreement of a limb's two joints above which it restarts.
    limb_frames : int
        Consecutive frames a limb must be that far before it restarts.
    limb_cameras : int
        Cameras a sequence needs for limbs to restart alone.
    """

    enabled: bool = True
    lost_mm: float = 60.0
    min_joints: int = 8
    reseed_fraction: float = 0.5
    limbs: bool = True
    limb_mm: float = 80.0
    limb_frames: int = 2
    limb_cameras: int = 3

    def __post_init__(self):
        check_fields(self, positive=("lost_mm", "reseed_fraction", "limb_mm"),
                     counts=("min_joints", "limb_frames", "limb_cameras"))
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


def far_limbs(joints: np.ndarray, triangulated: np.ndarray, limb_mm: float) -> tuple[str, ...]:
    """The :data:`LIMBS` whose two joints lie farther than ``limb_mm`` (mean) from the keypoints.

    Parameters
    ----------
    joints, triangulated : ndarray of shape (15, 3)
        The tracker's joints and the triangulated ones (NaN where not triangulated: a limb
        with a joint missing is not judged).
    limb_mm : float
    """
    d = 1000.0 * np.linalg.norm(np.asarray(joints) - np.asarray(triangulated), axis=-1)
    return tuple(name for name, (pair, _) in LIMBS.items()
                 if np.isfinite(d[pair]).all() and d[pair].mean() > limb_mm)


def limbs_to_restart(misses: dict, far: tuple[str, ...], frames: int
                     ) -> tuple[dict, tuple[str, ...]]:
    """The limbs far from the keypoints for ``frames`` consecutive frames.

    Parameters
    ----------
    misses : dict of str to int
        The previous frame's: for each limb then far, for how many consecutive frames.
    far : tuple of str
        This frame's far limbs (:func:`far_limbs`).
    frames : int

    Returns
    -------
    misses : dict of str to int
        This frame's.
    limbs : tuple of str
        Those of ``far`` that have been far for ``frames`` frames or more.
    """
    misses = {name: misses.get(name, 0) + 1 for name in far}
    return misses, tuple(name for name in far if misses[name] >= frames)


def reseed(particles: np.ndarray, logw: np.ndarray, state: np.ndarray, fraction: float,
           limbs: tuple[str, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Restart the lightest particles at a state, or only some limbs of it; weights become uniform.

    Parameters
    ----------
    particles : ndarray of shape (P, D)
    logw : ndarray of shape (P,)
    state : ndarray of shape (D,)
        Its root yaw (entry ``DOF_INDEX["root_yaw"]`` of the pose and of the motion prior's
        state) is moved by whole turns to the heaviest particle's.
    fraction : float
        Fraction of the particles that restart (at least one).
    limbs : tuple of str, optional
        :data:`LIMBS` names: only their pose entries restart (``state`` a 36-DOF pose), the
        rest of each particle is kept. Empty: the whole state restarts.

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
    state[yaw] -= 2 * np.pi * np.round((state[yaw] - reference) / (2 * np.pi))  # whole turns
    lightest = np.argsort(logw, kind="stable")[:k]
    if limbs:
        entries = np.concatenate([LIMBS[name][1] for name in limbs])
        out[np.ix_(lightest, entries)] = state[entries]
    else:
        out[lightest] = state
    return out, np.full(P, -np.log(P))
