"""Kinematics of 15 joint positions: retargeting, the root frame, and inverse kinematics.

Retargeting
-----------

The paper (section 3.1) learns its motion prior on training motion "retargeted to the body model of
the subject to be tracked". With 15 joint positions in place of joint angles, retargeting keeps the
direction of every segment of the training skeleton and imposes the subject's segment lengths,
walking the skeleton tree from the pelvis (:data:`eetrack.geometry.body.LENGTH_JOINTS` names the
lengths):

- the pelvis keeps its position; the hips go to ``pelvis +- hip_width / 2 * u`` with ``u`` the unit
  vector of the training hip line (right hip -> left hip), as in :func:`eetrack.geometry.body.
  forward_kinematics`;
- every other joint is its parent plus the subject's segment length times the unit direction
  of the training segment: thorax from the pelvis (torso), head and both shoulders from the thorax
  (head, clavicles), elbows from the shoulders, wrists from the elbows, knees from the hips, ankles
  from the knees.

The result is exact (segment lengths equal the body's to rounding) and keeps the joints consistent
with the cone model, whose parts join these joints.

The root frame is the one of :func:`root_from_joints`, vectorised: origin
at the pelvis, y along the hip line (right -> left), z the pelvis -> thorax direction made
orthogonal to y, x = y x z (forward). Its orientation as angles is ``R_root = Rz(yaw) Ry(pitch)
Rx(roll)`` (:func:`eetrack.geometry.body.root_rotation`), yaw unwrapped over time.

Inverse kinematics
------------------
:func:`pose_from_joints` gives the 36-DOF pose whose forward kinematics best matches 15 joints. It
initialises the tracker from known joints (the ground truth of the HumanEva protocol, or the
triangulated keypoints of an automatic start) and expresses any 15-joint trajectory as poses:
bounded non-linear least squares over the joint limits of
:func:`eetrack.geometry.body.pose_limits` (Levenberg-Marquardt with the joints at a limit held
there), started from the root frame given by the hips and the thorax.

The fit gives the same bits on every machine (issue #15): the tracker's particles all start at it,
and a one-ulp difference there becomes a different trajectory. So it uses no BLAS or LAPACK (scipy's
``least_squares`` does, in a CPU-dependent order): the Jacobian comes from forward kinematics, the
damped normal equations are formed and solved by Cholesky in a fixed order (:func:`_damped_step`).
Directions that no joint sees (the neck's twist) keep their start value.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from eetrack.geometry.body import (
    DOF_INDEX,
    LENGTH_JOINTS,
    N_DOF,
    BodyShape,
    J,
    forward_kinematics,
    pose_limits,
)
from eetrack.shapes import check_shape

__all__ = [
    "impose_lengths",
    "pose_from_joints",
    "retarget",
    "root_frame",
    "root_from_joints",
    "rpy_from_rotation",
]

_MAX_ITERATIONS = 500
_FD_STEP = 1e-6  # central differences of the forward kinematics, radians or metres

#: (joint, parent, length name) in tree order from the pelvis (the hips are placed separately)
_TREE: tuple[tuple[str, str, str], ...] = (
    ("thorax", "pelvis", "torso"),
    ("head", "thorax", "head"),
    ("l_shoulder", "thorax", "l_clavicle"),
    ("r_shoulder", "thorax", "r_clavicle"),
    ("l_elbow", "l_shoulder", "l_upperarm"),
    ("r_elbow", "r_shoulder", "r_upperarm"),
    ("l_wrist", "l_elbow", "l_forearm"),
    ("r_wrist", "r_elbow", "r_forearm"),
    ("l_knee", "l_hip", "l_thigh"),
    ("r_knee", "r_hip", "r_thigh"),
    ("l_ankle", "l_knee", "l_shin"),
    ("r_ankle", "r_knee", "r_shin"),
)


def _unit(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis (a zero vector stays zero)."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(norm, np.finfo(float).tiny)


def impose_lengths(joints: np.ndarray, shape: BodyShape) -> np.ndarray:
    """The tree walk of the module docstring, without input checks (hot path of the trackers).

    Parameters
    ----------
    joints : ndarray of shape (..., 15, 3)
    shape : BodyShape

    Returns
    -------
    ndarray of shape (..., 15, 3)
        Same segment directions, the body's segment lengths.
    """
    L = shape.lengths
    out = np.empty_like(joints)
    pelvis = joints[..., J["pelvis"], :]
    out[..., J["pelvis"], :] = pelvis
    hip_line = _unit(joints[..., J["l_hip"], :] - joints[..., J["r_hip"], :])
    out[..., J["l_hip"], :] = pelvis + 0.5 * L["hip_width"] * hip_line
    out[..., J["r_hip"], :] = pelvis - 0.5 * L["hip_width"] * hip_line
    for joint, parent, length in _TREE:
        j, p = J[joint], J[parent]
        out[..., j, :] = out[..., p, :] + L[length] * _unit(joints[..., j, :] - joints[..., p, :])
    return out


def retarget(joints: np.ndarray, shape: BodyShape) -> np.ndarray:
    """Apply training motion to a subject's body: keep segment directions, impose its lengths.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3) or (15, 3)
        Training joint positions, metres, docs/conventions.md order.
    shape : BodyShape
        The subject's segment lengths.

    Returns
    -------
    ndarray of the shape of ``joints``

    Raises
    ------
    ValueError
        If the joints are not finite or a segment has zero length (no direction to keep).
    """
    joints = _checked(joints)
    for name, (a, b) in LENGTH_JOINTS.items():
        d = np.linalg.norm(joints[..., J[a], :] - joints[..., J[b], :], axis=-1)
        if np.any(d < 1e-9):
            frame = int(np.argmax(np.atleast_1d(d) < 1e-9))
            raise ValueError(f"segment {name} ({a}-{b}) has zero length (frame {frame}): "
                             "its direction is undefined")
    return impose_lengths(joints, shape)


def root_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root position and rotation of joint positions (the construction of the module docstring).

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)

    Returns
    -------
    r : ndarray of shape (T, 3)
        The pelvis.
    R : ndarray of shape (T, 3, 3)
        ``world_from_root``: columns are the root's x (forward), y (left) and z (up) axes.
    """
    joints = _checked(joints)
    y = _unit(joints[..., J["l_hip"], :] - joints[..., J["r_hip"], :])
    up = joints[..., J["thorax"], :] - joints[..., J["pelvis"], :]
    z = _unit(up - y * np.sum(up * y, axis=-1, keepdims=True))
    x = np.cross(y, z)
    return joints[..., J["pelvis"], :].copy(), np.stack([x, y, z], axis=-1)


def rpy_from_rotation(R: np.ndarray, unwrap: bool = True) -> np.ndarray:
    """Roll, pitch and yaw of ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    Parameters
    ----------
    R : ndarray of shape (T, 3, 3)
    unwrap : bool
        Unwrap the yaw over the frames (no 2 pi jumps between consecutive frames).

    Returns
    -------
    ndarray of shape (T, 3)
        ``(roll, pitch, yaw)`` radians; pitch in [-pi/2, pi/2].
    """
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    if unwrap:
        yaw = np.unwrap(yaw, axis=0)
    return np.stack([roll, pitch, yaw], axis=-1)


def _checked(joints) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape[-2:] != (15, 3) or joints.ndim not in (2, 3):
        raise ValueError(f"joints must have shape (T, 15, 3) or (15, 3), got {joints.shape}")
    if not np.all(np.isfinite(joints)):
        raise ValueError("joints must be finite")
    return joints


# --------------------------------------------------------------------- inverse kinematics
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
    # scalar math (C library), not np.linalg.norm / np.arcsin: BLAS and NumPy's SIMD loops
    # differ between CPUs in the last bit (issue #15)
    y = joints[J["l_hip"]] - joints[J["r_hip"]]
    y = y / math.sqrt(float(np.sum(y * y)))
    up = joints[J["thorax"]] - joints[J["pelvis"]]
    z = up - y * float(np.sum(up * y))
    z = z / math.sqrt(float(np.sum(z * z)))
    x = np.cross(y, z)
    R = np.stack([x, y, z], axis=1)  # columns: body axes in the world
    pitch = -math.asin(min(max(float(R[2, 0]), -1.0), 1.0))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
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
    check_shape(joints, (15, 3), "joints", finite=True)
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

    x = _levenberg_marquardt(residual, x0, lo, hi, shape)
    fun = residual(x)
    rms = math.sqrt(float(np.sum(fun * fun)) / 15)
    return x, rms


def _jacobian(x: np.ndarray, shape: BodyShape) -> np.ndarray:
    """d(joints)/d(pose) (45, 36) by central differences of one batched forward kinematics."""
    n = x.shape[0]
    poses = np.repeat(x[None], 2 * n, axis=0)
    i = np.arange(n)
    poses[i, i] += _FD_STEP
    poses[n + i, i] -= _FD_STEP
    f = forward_kinematics(poses, shape).reshape(2 * n, -1)
    return np.ascontiguousarray(((f[:n] - f[n:]) / (2.0 * _FD_STEP)).T)


@njit(cache=True, nogil=True)
def _damped_step(jac, r, free, lam):
    """The step d of ``(A + lam (diag A + 1e-12)) d = -g``, ``A = Jf^T Jf``, ``g = Jf^T r``.

    ``jac`` (m, n) is the Jacobian, ``r`` (m,) the residual, ``free`` (n,) bool the entries that
    may move and ``lam`` the damping. ``Jf`` is ``jac`` with the columns of the held entries
    (``free`` False) zeroed; their steps are 0. Sums run in a fixed order and the system is
    solved by Cholesky (no BLAS). Returns d, shape (n,).
    """
    m, n = jac.shape
    a = np.zeros((n, n))
    g = np.zeros(n)
    for k in range(m):
        for i in range(n):
            if not free[i]:
                continue
            g[i] += jac[k, i] * r[k]
            for j in range(n):
                if free[j]:
                    a[i, j] += jac[k, i] * jac[k, j]
    for i in range(n):
        a[i, i] += lam * (a[i, i] + 1e-12)
    low = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            if i == j:
                low[i, i] = math.sqrt(max(s, 1e-300))
            else:
                low[i, j] = s / low[j, j]
    y = np.empty(n)
    for i in range(n):
        s = -g[i]
        for k in range(i):
            s -= low[i, k] * y[k]
        y[i] = s / low[i, i]
    d = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= low[k, i] * d[k]
        d[i] = s / low[i, i]
    return d


def _levenberg_marquardt(residual, x, lo, hi, shape: BodyShape) -> np.ndarray:
    """Minimise ``|residual(x)|^2`` over poses x (36,) within ``[lo, hi]``.

    Entries at a limit that the gradient pushes outwards are held there for the step. Returns the
    pose (36,) at which no damped step reduces the cost any more, or at which the step or the
    relative gain falls below 1e-10.
    """
    r = residual(x)
    cost = float(np.sum(r * r))
    lam = 1e-3
    for _ in range(_MAX_ITERATIONS):
        jac = _jacobian(x, shape)
        g = np.sum(jac * r[:, None], axis=0)
        free = ~(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))
        while True:
            trial = np.clip(x + _damped_step(jac, r, free, lam), lo, hi)
            r_trial = residual(trial)
            cost_trial = float(np.sum(r_trial * r_trial))
            if cost_trial < cost or lam > 1e10:
                break
            lam *= 10.0
        if not cost_trial < cost:  # no step reduces the cost any more
            return x
        moved = float(np.max(np.abs(trial - x)))
        gain = cost - cost_trial
        x, r, cost = trial, r_trial, cost_trial
        lam = max(lam * 0.1, 1e-12)
        if moved <= 1e-10 or gain <= 1e-10 * cost or cost <= 1e-24:
            break
    return x
