r"""Offline refinement of a tracked trajectory: every frame at once, with future frames.

The particle filters (:mod:`eetrack.inference.filters`) are causal: frame ``t`` is estimated from
frames up to ``t``. A recorded trial can do better. :func:`refine_trajectory` takes the filter's
joints as the starting point and solves one robust least-squares problem over all frames,
``X`` of shape (T, 15, 3):

.. math::

    \min_X \sum_{t,k,j} c_{tkj}\,\rho\!\left(\frac{|\pi_k(X_{tj}) - u_{tkj}|}{\sigma_k}\right)
      + \sum_{t,(a,b)} \frac{(|X_{ta} - X_{tb}| - L_{ab})^2}{\sigma_L^2}
      + \sum_{t,j} \frac{|X_{t+1,j} - 2X_{tj} + X_{t-1,j}|^2}{(a\,\Delta t^2)^2}
      + \sum_{t,j} \frac{|X_{tj} - \hat X_{tj}|^2}{\sigma_0^2},

- the keypoint term of :mod:`eetrack.observation.keypoints.keypoint_term` (the same detections
``u``, the
  same confidences ``c``, Cauchy's ``rho`` so that a wrong detection costs a bounded amount);
- fixed segment lengths ``L_ab`` (the filter's body model, whose segments are rigid: the median
  over the trial of the filter's joints);
- small accelerations (``a`` in m/s^2; ``Delta t`` the frame interval), which also carries the
  evidence of neighbouring frames into frames where a view is wrong or missing;
- the filter's estimate ``\hat X`` itself, weakly: it carries what the images said (edges,
  silhouette, the body's outline in every view) and keeps joints that no camera sees in place.

SciPy's ``least_squares`` (trust region reflective, ``lsmr`` on a sparse Jacobian, finite
differences grouped by the Jacobian's sparsity) solves it; each residual depends on one frame or
on three consecutive frames, so the cost grows linearly with the trial's length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from eetrack.config.configfile import check_fields
from eetrack.geometry.body import JOINT_NAMES, LENGTH_JOINTS, J
from eetrack.geometry.cameras import Camera

__all__ = ["BONES", "RefineConfig", "refine_trajectory"]

#: joint pairs whose distance the body model keeps fixed: its lengths', and pelvis to each hip
BONES = np.array([[J[a], J[b]] for a, b in (*LENGTH_JOINTS.values(), ("pelvis", "l_hip"),
                                            ("pelvis", "r_hip"))], dtype=np.int64)


@dataclass(frozen=True)
class RefineConfig:
    """Parameters of the offline refinement (``[refine]`` in a configuration file).

    Attributes
    ----------
    enabled : bool
        Refine the trajectory after tracking (needs 2D keypoints; without them nothing changes).
    sigma_height_fraction : float
        ``sigma_k`` of the keypoint residual as a fraction of camera k's image height.
    bone_sigma_m : float
        ``sigma_L``, metres.
    acceleration_m_s2 : float
        ``a``: the scale of a joint's acceleration, m/s^2.
    anchor_sigma_m : float
        ``sigma_0``: how far from the filter's estimate a joint may move at no cost, metres.
    min_confidence : float
        Detections below it are ignored.
    max_iterations : int
        Cap on the solver's function evaluations per variable group (``max_nfev``).
    """

    enabled: bool = True
    sigma_height_fraction: float = 0.005
    bone_sigma_m: float = 0.01
    acceleration_m_s2: float = 40.0
    anchor_sigma_m: float = 0.15
    min_confidence: float = 0.3
    max_iterations: int = 60

    def __post_init__(self):
        check_fields(self, positive=("sigma_height_fraction", "bone_sigma_m",
                                     "acceleration_m_s2", "anchor_sigma_m"),
                     counts=("max_iterations",), probabilities=("min_confidence",))


def _keypoint_rows(xy: np.ndarray, confidence: np.ndarray, min_confidence: float):
    """The detections used: (t, k, j) indices, pixels and weights of every one kept."""
    keep = (confidence >= min_confidence) & np.isfinite(xy).all(axis=-1)
    t, k, j = np.nonzero(keep)
    return t, k, j, xy[t, k, j], np.sqrt(confidence[t, k, j])


def _sparsity(T: int, keypoint_rows: tuple[np.ndarray, np.ndarray], n_bones: int
              ) -> coo_matrix:
    """Which variables (t, j, axis) each residual depends on (``keypoint_rows``: t and j)."""
    n_joints = len(JOINT_NAMES)
    var = np.arange(T * n_joints * 3).reshape(T, n_joints, 3)
    rows, cols = [], []
    start = 0
    kt, kj = keypoint_rows
    for axis in range(2):  # keypoint residuals: x and y of each detection, its joint's 3 axes
        r = start + axis * len(kt) + np.arange(len(kt))
        rows.append(np.repeat(r, 3))
        cols.append(var[kt, kj].reshape(-1))
    start += 2 * len(kt)
    bt = np.repeat(np.arange(T), n_bones)
    bb = np.tile(np.arange(n_bones), T)
    r = start + np.arange(T * n_bones)
    for end in range(2):
        rows.append(np.repeat(r, 3))
        cols.append(var[bt, BONES[bb, end]].reshape(-1))
    start += T * n_bones
    if T >= 3:
        inner = var[1:-1].reshape(-1)
        r = start + np.arange(inner.size)
        for shift in (-n_joints * 3, 0, n_joints * 3):
            rows.append(r)
            cols.append(inner + shift)
        start += inner.size
    rows.append(start + np.arange(var.size))
    cols.append(var.reshape(-1))
    start += var.size
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    return coo_matrix((np.ones(rows.size), (rows, cols)), shape=(start, var.size))


def refine_trajectory(joints: np.ndarray, xy: np.ndarray, confidence: np.ndarray,
                      cameras: list[Camera], fps: float, config: RefineConfig | None = None
                      ) -> tuple[np.ndarray, dict]:
    """The trajectory that best fits the keypoints, the body and smooth motion (module docstring).

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        The filter's joints, metres: the start and the anchor.
    xy : ndarray of shape (T, C, 15, 2)
        The subject's 15 joints in every camera, pixels, NaN where not detected (the tracked
        subject's :class:`eetrack.observation.keypoints.keypoint_term.SubjectKeypoints`).
    confidence : ndarray of shape (T, C, 15)
    cameras : list of Camera
        C cameras.
    fps : float
        Frame rate.
    config : RefineConfig, optional

    Returns
    -------
    refined : ndarray of shape (T, 15, 3)
    info : dict
        ``iterations`` (function evaluations), ``cost_before``, ``cost_after`` and
        ``keypoints_used``.
    """
    config = config or RefineConfig()
    joints = np.asarray(joints, dtype=np.float64)
    T, n_joints = joints.shape[:2]
    if xy.shape[:1] != (T,) or xy.shape[2:] != (n_joints, 2) or len(cameras) != xy.shape[1]:
        raise ValueError(f"keypoints of shape {xy.shape} do not fit joints of shape "
                         f"{joints.shape} and {len(cameras)} cameras")
    kt, kk, kj, uv, weight = _keypoint_rows(xy, confidence, config.min_confidence)
    sigma = config.sigma_height_fraction * np.array([cam.size[1] for cam in cameras])[kk]
    lengths = np.median(np.linalg.norm(joints[:, BONES[:, 0]] - joints[:, BONES[:, 1]],
                                       axis=-1), axis=0)  # (B,)
    accel = config.acceleration_m_s2 / fps ** 2
    by_camera = [np.flatnonzero(kk == k) for k in range(len(cameras))]

    def residuals(flat: np.ndarray) -> np.ndarray:
        X = flat.reshape(T, n_joints, 3)
        pix = np.empty((len(kt), 2))
        for k, rows in enumerate(by_camera):
            if rows.size:
                pix[rows] = cameras[k].project(X[kt[rows], kj[rows]])
        r_kp = (pix - uv) * (weight / sigma)[:, None]
        bones = np.linalg.norm(X[:, BONES[:, 0]] - X[:, BONES[:, 1]], axis=-1)
        r_bone = ((bones - lengths) / config.bone_sigma_m).reshape(-1)
        r_acc = ((X[2:] - 2 * X[1:-1] + X[:-2]) / accel).reshape(-1)
        r_anchor = ((X - joints) / config.anchor_sigma_m).reshape(-1)
        return np.concatenate([r_kp[:, 0], r_kp[:, 1], r_bone, r_acc, r_anchor])

    start = joints.reshape(-1)
    before = residuals(start)
    solution = least_squares(
        residuals, start, jac_sparsity=_sparsity(T, (kt, kj), len(BONES)), method="trf",
        tr_solver="lsmr", loss="cauchy", f_scale=1.0, x_scale=0.01,
        max_nfev=config.max_iterations)
    info = {"iterations": int(solution.nfev),
            "cost_before": float(np.log1p(before ** 2).sum() / 2),
            "cost_after": float(solution.cost), "keypoints_used": int(len(kt))}
    return solution.x.reshape(T, n_joints, 3), info
