r"""The output pose of ``ee``: the pose filter's joints fused with the end-effector estimates.

The pose filter of ``ee`` (eq. 2) can only return poses of its state model. With a motion prior
that is ``(r, o, y~)`` with K = 6 PCA coordinates (eqs. 6-8), whose representation error on a
subject the prior has not seen is large exactly at the limbs: projecting the ground truth of the
CMU walks onto a prior trained on the other subjects leaves 22-54 mm at the elbows, 42-85 mm at
the wrists and 23-45 mm at the knees (``experiments/endeffector_experiment.py`` prints this
floor). The limb filters track ``g`` in full 3D and are not bound to that subspace, so eetrack
(beyond the paper, which reports the pose filter's estimate) returns, per frame, the product of
two Gaussian estimates of each of the eight limb joints (elbows, wrists, knees, ankles):

* the pose filter's joint ``x_j`` with variance ``sigma_pose^2 + s_j^2``, ``s_j^2`` the weighted
  spread of the particles' joint (per axis) and ``sigma_pose`` the model's own error;
* the limb filter's joint with the variances of eq. (5)'s ``Sigma_g``: ``var_p`` at the proximal
  end and ``var_p + L^2 var_d`` at the distal end (``L`` the limb length), its precision scaled
  by the limb's visibility weight (:func:`eetrack.inference.limb_constraint.limb_weights`).

A limb filter that has lost its limb must not drag the output away: a limb whose proximal or
distal joint lies more than ``gate`` combined standard deviations from the pose filter's is left
out (the pose filter's joints are kept). Segment lengths are restored afterwards
(:func:`eetrack.geometry.kinematics.impose_lengths`, which keeps the segment directions).
"""

from __future__ import annotations

import numpy as np

from eetrack.geometry.body import BodyShape
from eetrack.geometry.kinematics import impose_lengths
from eetrack.geometry.limbs import LIMB_JOINTS, limb_lengths
from eetrack.inference.filters import normalise_log_weights

__all__ = ["fuse_end_effectors", "joint_spread"]


def joint_spread(joints: np.ndarray, logw: np.ndarray) -> np.ndarray:
    """Weighted per-axis variance of the particles' joints, averaged over the axes.

    Parameters
    ----------
    joints : ndarray of shape (P, 15, 3)
    logw : ndarray of shape (P,)
        Log weights (need not be normalised).

    Returns
    -------
    ndarray of shape (15,)
        m^2.
    """
    w = np.exp(normalise_log_weights(logw))
    mean = np.einsum("p,pjk->jk", w, joints)
    return np.einsum("p,pjk->j", w, (joints - mean) ** 2) / 3.0


def fuse_end_effectors(pose_joints: np.ndarray, pose_var: np.ndarray, estimate,
                       shape: BodyShape, sigma_p_m: float, sigma_dir_rad: float,
                       weights: np.ndarray, sigma_pose_m: float, gate: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Fuse the pose filter's joints with the limb filters' estimate (module docstring).

    Parameters
    ----------
    pose_joints : ndarray of shape (15, 3)
        The pose filter's estimate.
    pose_var : ndarray of shape (15,)
        Its particles' spread per joint (:func:`joint_spread`), m^2.
    estimate : eetrack.inference.endeffectors.LimbEstimate
        The end-effector estimate ``g`` of the frame.
    shape : BodyShape
    sigma_p_m, sigma_dir_rad : float
        ``Sigma_g`` of eq. (5) (widened by the limb filter's own spread, as there).
    weights : ndarray of shape (4,)
        Visibility weights of the limbs, in [0, 1].
    sigma_pose_m : float
        The pose model's own error per joint.
    gate : float
        A limb further than this many combined standard deviations from the pose is left out.

    Returns
    -------
    joints : ndarray of shape (15, 3)
        The fused pose, with the body's segment lengths.
    used : ndarray of shape (4,) bool
        The limbs that entered the fusion.
    """
    joints = np.array(pose_joints, dtype=np.float64)
    var_p, var_d = estimate.constraint_variances(sigma_p_m, sigma_dir_rad)  # eq. (5), (4,)
    limb_var = np.stack([var_p, var_p + limb_lengths(shape) ** 2 * var_d], axis=1)  # (4, 2)
    limb_pos = np.stack([estimate.proximal, estimate.distal], axis=1)  # (4, 2, 3)
    x_pos = joints[LIMB_JOINTS]  # (4, 2, 3)
    x_var = sigma_pose_m**2 + np.asarray(pose_var)[LIMB_JOINTS]  # (4, 2)
    # Mahalanobis distance per joint (3 axes), both estimates' variances
    m2 = np.sum((limb_pos - x_pos) ** 2, axis=-1) / (x_var + limb_var)
    w = np.asarray(weights, dtype=np.float64)
    used = (w > 0) & np.all(m2 <= 3.0 * gate**2, axis=1)
    precision_limb = np.where(used[:, None], w[:, None] / limb_var, 0.0)
    precision_pose = 1.0 / x_var
    fused = ((precision_pose[..., None] * x_pos + precision_limb[..., None] * limb_pos)
             / (precision_pose + precision_limb)[..., None])
    joints[LIMB_JOINTS] = fused
    return impose_lengths(joints, shape), used
