"""Pose from joint positions: the 36-DOF pose whose forward kinematics best matches 15 joints.

Used to initialise the tracker from ground truth (the HumanEva protocol) and to express any
15-joint trajectory as poses. Bounded non-linear least squares over the joint limits of
:func:`eetrack.body.pose_limits`, started from the root frame given by the hips and the thorax.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from eetrack.geometry.body import DOF_INDEX, N_DOF, BodyShape, J, forward_kinematics, pose_limits

__all__ = ["pose_from_joints", "root_from_joints"]


def root_from_joints(joints: np.ndarray) -> np.ndarray:
    """Root position and orientation ``(r, o)`` from the pelvis, hips and thorax.

    Parameters
    ----------
    joints : ndarray of shape (15, 3)

    Returns
    -------
    ndarray of shape (6,)
        ``(x, y, z, roll, pitch, yaw)``.
    """
    y = joints[J["l_hip"]] - joints[J["r_hip"]]
    y /= np.linalg.norm(y)
    up = joints[J["thorax"]] - joints[J["pelvis"]]
    z = up - y * (up @ y)
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    R = np.stack([x, y, z], axis=1)  # columns: body axes in the world
    pitch = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.concatenate([joints[J["pelvis"]], [roll, pitch, yaw]])


def pose_from_joints(joints: np.ndarray, shape: BodyShape, initial: np.ndarray | None = None
                     ) -> tuple[np.ndarray, float]:
    """Fit a pose to 15 joint positions.

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
        Target joint positions, metres.
    shape : BodyShape
        Segment lengths of the model; with lengths measured on ``joints`` the fit is exact up to
        the joint limits.
    initial : ndarray of shape (36,), optional
        Starting pose (for example the previous frame's fit).

    Returns
    -------
    pose : ndarray of shape (36,)
    rms_m : float
        Root-mean-square joint distance of the fit, metres.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape != (15, 3) or not np.all(np.isfinite(joints)):
        raise ValueError(f"joints must be finite with shape (15, 3), got {joints.shape}")
    lo, hi = pose_limits()
    if initial is None:
        initial = np.zeros(N_DOF)
        initial[:6] = root_from_joints(joints)
        # slightly bent elbows and knees keep the solver off the joint-limit corner
        for name in ("l_elbow_flexion", "r_elbow_flexion", "l_knee_flexion", "r_knee_flexion"):
            initial[DOF_INDEX[name]] = 0.1
    x0 = np.clip(initial, np.where(np.isfinite(lo), lo + 1e-6, -np.inf),
                 np.where(np.isfinite(hi), hi - 1e-6, np.inf))

    def residual(x):
        return (forward_kinematics(x, shape) - joints).ravel()

    fit = least_squares(residual, x0, bounds=(lo, hi), x_scale=1.0, xtol=1e-10, ftol=1e-10)
    rms = float(np.sqrt(np.mean(np.sum(fit.fun.reshape(15, 3) ** 2, axis=1))))
    return fit.x, rms
