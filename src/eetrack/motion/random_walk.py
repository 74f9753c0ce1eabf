"""Motion models: the Gaussian random walk over the 36-DOF pose (the baseline dynamics).

The baseline tracker of the paper's comparison ("traditional particle filtering") diffuses every
pose entry independently, ``x_t ~ N(x_{t-1}, diag(sigma^2))``, the first-order Gaussian
auto-regression of eq. (8) written in joint angles instead of PCA coordinates. Standard deviations
are given per frame at a reference rate of 60 Hz and scaled linearly with the frame interval
(the displacement of a body moving at a given speed is proportional to the interval). Samples
are clipped to the joint limits of :func:`eetrack.geometry.body.pose_limits`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from eetrack.config.configfile import check_fields
from eetrack.geometry.body import DOF_NAMES, N_DOF, BodyShape, forward_kinematics, pose_limits
from eetrack.geometry.kinematics import pose_from_joints

__all__ = ["RandomWalk", "RandomWalkConfig"]

REFERENCE_FPS = 60.0


@dataclass(frozen=True)
class RandomWalkConfig:
    """Per-frame standard deviations at 60 Hz.

    Attributes
    ----------
    root_position_m : float
        Horizontal root position (x, y).
    root_height_m : float
        Vertical root position.
    root_tilt_rad : float
        Root roll and pitch.
    root_yaw_rad : float
    trunk_rad : float
        Waist and neck angles.
    clavicle_rad : float
    shoulder_rad : float
        Shoulder flexion; abduction and rotation use ``shoulder_minor_rad``.
    shoulder_minor_rad : float
    elbow_rad : float
        Elbow flexion.
    hip_rad : float
        Hip flexion; abduction and rotation use ``hip_minor_rad``.
    hip_minor_rad : float
    knee_rad : float
        Knee flexion.
    hinge_minor_rad : float
        Elbow carrying angle and knee valgus.
    """

    root_position_m: float = 0.012
    root_height_m: float = 0.006
    root_tilt_rad: float = 0.015
    root_yaw_rad: float = 0.03
    trunk_rad: float = 0.02
    clavicle_rad: float = 0.01
    shoulder_rad: float = 0.05
    shoulder_minor_rad: float = 0.03
    elbow_rad: float = 0.06
    hip_rad: float = 0.06
    hip_minor_rad: float = 0.025
    knee_rad: float = 0.08
    hinge_minor_rad: float = 0.01

    def __post_init__(self):
        check_fields(self, nonnegative=[f.name for f in fields(self)])

    def std(self) -> np.ndarray:
        """Standard deviations of the 36 pose entries at 60 Hz, ndarray of shape (36,)."""
        out = np.empty(N_DOF)
        for i, name in enumerate(DOF_NAMES):
            out[i] = self._std_of(name)
        return out

    def _std_of(self, name: str) -> float:
        if name in ("root_x", "root_y"):
            return self.root_position_m
        if name == "root_z":
            return self.root_height_m
        if name in ("root_roll", "root_pitch"):
            return self.root_tilt_rad
        if name == "root_yaw":
            return self.root_yaw_rad
        if name.startswith(("waist", "neck")):
            return self.trunk_rad
        if "clavicle" in name:
            return self.clavicle_rad
        if "carrying" in name or "valgus" in name:
            return self.hinge_minor_rad
        for joint in ("shoulder", "hip"):
            if f"{joint}_" in name:
                major = name.endswith("flexion")
                return getattr(self, f"{joint}_rad" if major else f"{joint}_minor_rad")
        if "elbow" in name:
            return self.elbow_rad
        if "knee" in name:
            return self.knee_rad
        raise KeyError(name)


class RandomWalk:
    """Gaussian random-walk dynamics over the 36-DOF pose, with joint limits.

    A pose state model: the tracker's particles are poses ``x = (r, o, theta)``
    (:mod:`eetrack.geometry.body`); any state model offers the same three methods
    (:meth:`initial_state`, :meth:`joints`, :meth:`propagate`).

    Parameters
    ----------
    config : RandomWalkConfig
    shape : BodyShape
        The subject's body (forward kinematics).
    fps : float
        Frame rate of the sequence; the standard deviations scale with ``60 / fps``.
    """

    def __init__(self, config: RandomWalkConfig, shape: BodyShape, fps: float):
        self.shape = shape
        self.std = config.std() * (REFERENCE_FPS / fps)
        self.lower, self.upper = pose_limits()

    def initial_state(self, joints: np.ndarray) -> np.ndarray:
        """The pose fitted to 15 joints, ndarray of shape (36,)."""
        return pose_from_joints(joints, self.shape)[0]

    def joints(self, states: np.ndarray) -> np.ndarray:
        """Joint positions of poses, (P, 36) -> (P, 15, 3)."""
        return forward_kinematics(states, self.shape)

    def propagate(self, particles: np.ndarray, scale: float, rng: np.random.Generator
                  ) -> np.ndarray:
        """Sample ``x_t ~ N(x_{t-1}, (scale * sigma)^2)`` and clip to the joint limits.

        Parameters
        ----------
        particles : ndarray of shape (P, 36)
        scale : float
            Multiplies the standard deviations (annealing layers shrink it).

        Returns
        -------
        ndarray of shape (P, 36)
        """
        noisy = particles + rng.standard_normal(particles.shape) * (scale * self.std)
        return np.clip(noisy, self.lower, self.upper)
