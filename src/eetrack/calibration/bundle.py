"""Bundle adjustment: cameras, free 3D points and rigid objects refined together.

The model is :mod:`eetrack.geometry.cameras`' (``x_cam = R X + t``, OpenCV distortion); every
pixel observation contributes the residual ``project(camera, X) - observed`` (2 values, pixels)
and :func:`scipy.optimize.least_squares` minimises the sum of a robust loss of them with a sparse
Jacobian (finite differences over the ``jac_sparsity`` pattern of :meth:`BundleProblem.sparsity`).

Parameters, in the order of the vector ``x``:

- per camera, its extrinsics ``(rvec, t)`` (6; world -> camera) unless the camera is fixed;
- per camera, the free ones of its intrinsics :data:`INTRINSICS` ``(f, cx, cy, k1, k2, p1, p2)``:
  ``f`` scales ``fx`` and ``fy`` together (their ratio, the skew ``K[0, 1]`` and ``k3`` keep
  their start values);
- per free point, its world position (3);
- per rigid object pose, ``(rvec, t)`` (6; object -> world: ``X = R(rvec) @ local + t``) unless
  the pose is fixed.

Targets are either **free points** (what calibration from keypoints needs: every point is
unknown) or **poses of a rigid object** whose points are known in its own frame (a calibration
board: ``local_points`` are its corners, every pose one placement of it). One problem may hold
both kinds.

The gauge (the world frame) must be fixed by the caller: by default camera 0's extrinsics are
fixed (the world is camera 0's frame, or wherever its start places it); give
``fixed_cameras=()`` and ``fixed_poses=(k,)`` to let an object's pose ``k`` define the world
instead. With free points only, the scale is not observable: it stays near its start value (the
trust region's minimum-norm steps) and the caller sets it afterwards.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from eetrack.geometry.cameras import Camera

__all__ = ["INTRINSICS", "BundleProblem", "BundleResult", "PointObservations",
           "PoseObservations", "bundle_adjust", "pose_matrices"]

#: the intrinsics a bundle adjustment may refine, in this order per camera
INTRINSICS = ("f", "cx", "cy", "k1", "k2", "p1", "p2")


@dataclass(frozen=True)
class PointObservations:
    """Pixels of free 3D points.

    Parameters
    ----------
    camera : ndarray of shape (M,), int
        Index of the observing camera.
    point : ndarray of shape (M,), int
        Index of the observed point (a row of ``points``).
    pixels : ndarray of shape (M, 2)
        Observed (distorted) pixel positions.
    """

    camera: np.ndarray
    point: np.ndarray
    pixels: np.ndarray


@dataclass(frozen=True)
class PoseObservations:
    """Pixels of the known points of a rigid object in its poses (a board's corners).

    Parameters
    ----------
    camera : ndarray of shape (M,), int
        Index of the observing camera.
    pose : ndarray of shape (M,), int
        Index of the object's pose (a row of ``poses``).
    local : ndarray of shape (M,), int
        Index of the object's point (a row of ``local_points``).
    pixels : ndarray of shape (M, 2)
        Observed (distorted) pixel positions.
    """

    camera: np.ndarray
    pose: np.ndarray
    local: np.ndarray
    pixels: np.ndarray


@dataclass(frozen=True)
class BundleResult:
    """The refined cameras and targets, and how well they fit.

    Attributes
    ----------
    cameras : list of Camera
        Refined, in the input order.
    points : ndarray of shape (P, 3) or None
        Refined free points.
    poses : ndarray of shape (B, 6) or None
        Refined object poses ``(rvec, t)``, object -> world.
    point_residuals : ndarray of shape (Mp, 2)
        ``projected - observed`` pixels of every point observation (input order).
    pose_residuals : ndarray of shape (Mb, 2)
        The same for every pose observation.
    rms_camera : dict of str to float
        RMS reprojection error (pixels, over both coordinates' Euclidean norm) per camera name;
        NaN for a camera with no observations.
    rms_pair : dict of (str, str) to float
        Per pair of cameras (names in input order) that see a common target: the RMS over the
        observations, in both cameras, of the targets both see.
    success : bool
    message : str
        :func:`scipy.optimize.least_squares`' status.
    nfev : int
        Residual evaluations.
    """

    cameras: list
    points: np.ndarray | None
    poses: np.ndarray | None
    point_residuals: np.ndarray
    pose_residuals: np.ndarray
    rms_camera: dict
    rms_pair: dict
    success: bool
    message: str
    nfev: int

    @property
    def rms(self) -> float:
        """RMS reprojection error over all observations, pixels."""
        e = np.concatenate([self.point_residuals, self.pose_residuals])
        return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))) if len(e) else float("nan")


def pose_matrices(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations and translations of ``(rvec, t)`` poses.

    Parameters
    ----------
    poses : ndarray of shape (B, 6)

    Returns
    -------
    R : ndarray of shape (B, 3, 3)
    t : ndarray of shape (B, 3)
    """
    poses = np.asarray(poses, float).reshape(-1, 6)
    R = np.array([cv2.Rodrigues(p[:3].reshape(3, 1))[0] for p in poses]).reshape(-1, 3, 3)
    return R, poses[:, 3:].copy()


def _intrinsic_mask(refine, n_cameras: int) -> np.ndarray:
    """``refine`` (names for all cameras, or a (C, 7) bool array) as a (C, 7) bool array."""
    if isinstance(refine, np.ndarray) and refine.dtype == bool:
        if refine.shape != (n_cameras, len(INTRINSICS)):
            raise ValueError(f"refine_intrinsics must have shape ({n_cameras}, "
                             f"{len(INTRINSICS)}), got {refine.shape}")
        return refine.copy()
    unknown = sorted(set(refine) - set(INTRINSICS))
    if unknown:
        raise ValueError(f"refine_intrinsics: unknown names {unknown} (known: {INTRINSICS})")
    row = np.array([name in refine for name in INTRINSICS])
    return np.tile(row, (n_cameras, 1))


def _index_array(values, count: int, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.int64).ravel()
    if arr.size and (arr.min() < 0 or arr.max() >= count):
        raise ValueError(f"{what} index out of range 0..{count - 1}")
    return arr


class BundleProblem:
    """A bundle adjustment problem: the parameter vector, residuals and Jacobian pattern.

    Parameters
    ----------
    cameras : sequence of Camera
        Start values (and the fixed parts: size, skew, ``fy / fx``, ``k3``).
    points : ndarray of shape (P, 3), optional
        Start positions of the free points.
    point_obs : PointObservations, optional
    poses : ndarray of shape (B, 6), optional
        Start poses ``(rvec, t)`` of the rigid object, object -> world.
    local_points : ndarray of shape (L, 3), optional
        The object's points in its own frame (required with ``poses``).
    pose_obs : PoseObservations, optional
    refine_intrinsics : sequence of str or ndarray of shape (C, 7) of bool
        The intrinsics (:data:`INTRINSICS`) refined for every camera, or a mask per camera;
        ``()`` (the default) keeps all intrinsics fixed.
    fixed_cameras : sequence of int
        Cameras whose extrinsics stay as given (default camera 0: the gauge).
    fixed_poses : sequence of int
        Object poses that stay as given (``fixed_cameras=(), fixed_poses=(0,)``: the object's
        pose 0 is the world frame).
    """

    def __init__(self, cameras: Sequence[Camera], *, points=None, point_obs=None, poses=None,
                 local_points=None, pose_obs=None, refine_intrinsics=(),
                 fixed_cameras=(0,), fixed_poses=()):
        self.cameras = list(cameras)
        C = len(self.cameras)
        self.points0 = np.zeros((0, 3)) if points is None else np.asarray(points, float)
        self.poses0 = np.zeros((0, 6)) if poses is None else np.asarray(poses, float)
        self.local = np.zeros((0, 3)) if local_points is None else np.asarray(local_points, float)
        P, B = len(self.points0), len(self.poses0)
        empty = np.zeros(0, np.int64)
        po = point_obs or PointObservations(empty, empty, np.zeros((0, 2)))
        bo = pose_obs or PoseObservations(empty, empty, empty, np.zeros((0, 2)))
        self.p_cam = _index_array(po.camera, C, "point observation camera")
        self.p_idx = _index_array(po.point, P, "point observation point")
        self.p_pix = np.asarray(po.pixels, float).reshape(-1, 2)
        self.b_cam = _index_array(bo.camera, C, "pose observation camera")
        self.b_idx = _index_array(bo.pose, B, "pose observation pose")
        self.b_loc = _index_array(bo.local, len(self.local), "pose observation local point")
        self.b_pix = np.asarray(bo.pixels, float).reshape(-1, 2)
        if not (len(self.p_cam) == len(self.p_idx) == len(self.p_pix)
                and len(self.b_cam) == len(self.b_idx) == len(self.b_loc) == len(self.b_pix)):
            raise ValueError("observation arrays must have the same length")
        self.intr_mask = _intrinsic_mask(refine_intrinsics, C)
        self.cam_free = np.ones(C, bool)
        self.cam_free[_index_array(fixed_cameras, C, "fixed camera")] = False
        self.pose_free = np.ones(B, bool)
        self.pose_free[_index_array(fixed_poses, B, "fixed pose")] = False
        self._layout()

    # ------------------------------------------------------------------ parameter layout
    def _layout(self) -> None:
        """Column offsets of every block of ``x`` (-1: the block is fixed)."""
        C, P, B = len(self.cameras), len(self.points0), len(self.poses0)
        n = 0
        self.ext_col = np.full(C, -1)
        for c in np.flatnonzero(self.cam_free):
            self.ext_col[c], n = n, n + 6
        self.intr_col = np.full((C, len(INTRINSICS)), -1)
        for c, k in zip(*np.nonzero(self.intr_mask), strict=True):
            self.intr_col[c, k], n = n, n + 1
        self.point_col = n + 3 * np.arange(P)
        n += 3 * P
        self.pose_col = np.full(B, -1)
        for b in np.flatnonzero(self.pose_free):
            self.pose_col[b], n = n, n + 6
        self.n_params = n

    @staticmethod
    def _intrinsics(cam: Camera) -> np.ndarray:
        return np.array([cam.K[0, 0], cam.K[0, 2], cam.K[1, 2], *cam.dist[:4]])

    @property
    def x0(self) -> np.ndarray:
        """The start parameter vector, shape (n_params,)."""
        x = np.empty(self.n_params)
        for c, cam in enumerate(self.cameras):
            if self.ext_col[c] >= 0:
                x[self.ext_col[c]:self.ext_col[c] + 6] = np.concatenate([cam.rvec, cam.t])
            free = self.intr_col[c] >= 0
            x[self.intr_col[c][free]] = self._intrinsics(cam)[free]
        x[self.point_col[:, None] + np.arange(3)] = self.points0
        free = self.pose_col >= 0
        x[self.pose_col[free][:, None] + np.arange(6)] = self.poses0[free]
        return x

    def unpack(self, x: np.ndarray) -> tuple[list, np.ndarray, np.ndarray]:
        """Cameras, points (P, 3) and poses (B, 6) of a parameter vector."""
        cameras = []
        for c, cam in enumerate(self.cameras):
            rvec, t = cam.rvec, cam.t
            if self.ext_col[c] >= 0:
                rvec, t = x[self.ext_col[c]:self.ext_col[c] + 3], x[self.ext_col[c] + 3:
                                                                    self.ext_col[c] + 6]
            intr = self._intrinsics(cam)
            free = self.intr_col[c] >= 0
            intr[free] = x[self.intr_col[c][free]]
            K = cam.K.copy()
            aspect, skew = cam.K[1, 1] / cam.K[0, 0], cam.K[0, 1] / cam.K[0, 0]
            K[0, 0], K[1, 1], K[0, 1] = intr[0], intr[0] * aspect, intr[0] * skew
            K[0, 2], K[1, 2] = intr[1], intr[2]
            dist = np.concatenate([intr[3:], cam.dist[4:]])
            cameras.append(Camera.from_rvec(cam.name, cam.size, K, dist, rvec, t))
        points = x[self.point_col[:, None] + np.arange(3)] if len(self.points0) else self.points0
        poses = self.poses0.copy()
        free = self.pose_col >= 0
        poses[free] = x[self.pose_col[free][:, None] + np.arange(6)]
        return cameras, points, poses

    # ------------------------------------------------------------------ residuals
    def _world_points(self, points: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """World positions of every observation's target, point observations first (M, 3)."""
        R, t = pose_matrices(poses)
        board = (np.einsum("mij,mj->mi", R[self.b_idx], self.local[self.b_loc]) + t[self.b_idx]
                 if len(self.b_idx) else np.zeros((0, 3)))
        return np.concatenate([points[self.p_idx] if len(self.p_idx) else np.zeros((0, 3)),
                               board])

    def residual_pixels(self, x: np.ndarray) -> np.ndarray:
        """``projected - observed`` of every observation, point observations first, (M, 2)."""
        cameras, points, poses = self.unpack(x)
        X = self._world_points(points, poses)
        cam = np.concatenate([self.p_cam, self.b_cam])
        observed = np.concatenate([self.p_pix, self.b_pix])
        out = np.empty_like(observed)
        for c, camera in enumerate(cameras):
            rows = np.flatnonzero(cam == c)
            out[rows] = camera.project(X[rows]) - observed[rows]
        return out

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """The flat residual vector of :meth:`residual_pixels`, shape (2 M,)."""
        return self.residual_pixels(x).ravel()

    def sparsity(self) -> coo_matrix:
        """Which parameters every residual depends on, shape (2 M, n_params) (``jac_sparsity``)."""
        cam = np.concatenate([self.p_cam, self.b_cam])
        M = len(cam)
        cols = [np.concatenate([np.where(self.ext_col[cam, None] >= 0,
                                         self.ext_col[cam, None] + np.arange(6), -1),
                                self.intr_col[cam]], axis=1)]
        target = np.full((M, 6), -1)
        target[:len(self.p_idx), :3] = self.point_col[self.p_idx, None] + np.arange(3)
        pc = self.pose_col[self.b_idx, None]
        target[len(self.p_idx):] = np.where(pc >= 0, pc + np.arange(6), -1)
        cols = np.concatenate([*cols, target], axis=1)  # (M, 19): -1 where fixed
        rows = np.repeat(np.arange(M), cols.shape[1]).reshape(M, -1)
        keep = cols >= 0
        r, c = rows[keep], cols[keep]
        r2 = np.concatenate([2 * r, 2 * r + 1])
        return coo_matrix((np.ones(len(r2)), (r2, np.concatenate([c, c]))),
                          shape=(2 * M, self.n_params))

    # ------------------------------------------------------------------ solving
    def solve(self, loss: str = "soft_l1", f_scale: float = 1.0, max_nfev: int | None = None,
              ftol: float = 1e-10) -> BundleResult:
        """Minimise the robust reprojection cost (trust-region reflective, sparse Jacobian).

        Parameters
        ----------
        loss : str
            :func:`scipy.optimize.least_squares`' loss: ``"soft_l1"`` (the default, convex),
            ``"cauchy"`` (rejects gross outliers more strongly; needs a good start),
            ``"linear"`` (plain least squares); ``"huber"`` also works but needs about three
            times the evaluations.
        f_scale : float
            Pixels at which the robust loss starts to down-weight a residual.
        max_nfev : int, optional
            Limit of residual evaluations (SciPy's default otherwise).
        ftol : float
            Relative change of the cost at which it stops (also ``xtol``).

        Returns
        -------
        BundleResult
        """
        x0 = self.x0
        if self.n_params == 0 or len(self.p_cam) + len(self.b_cam) == 0:
            return self.result(x0, True, "nothing to refine", 0)
        # columns scaled by the Jacobian's norms and LSMR solved to full accuracy in every
        # trust-region step: SciPy's default LSMR tolerances stall on a bundle adjustment's
        # conditioning (thousands of evaluations where 15 do)
        focal = self.intr_col[:, 0][self.intr_col[:, 0] >= 0]
        bad = np.full(2 * (len(self.p_cam) + len(self.b_cam)), 1e6)

        def residuals(x):  # a step to a focal length <= 0 is refused by a huge cost
            return bad if np.any(x[focal] <= 0) else self.residuals(x)

        sol = least_squares(residuals, x0, jac_sparsity=self.sparsity(), method="trf",
                            loss=loss, f_scale=f_scale, x_scale="jac", ftol=ftol, xtol=ftol,
                            max_nfev=max_nfev, tr_solver="lsmr",
                            tr_options={"atol": 1e-10, "btol": 1e-10,
                                        "maxiter": max(1000, 2 * self.n_params)})
        return self.result(sol.x, bool(sol.success), str(sol.message), int(sol.nfev))

    def result(self, x: np.ndarray, success: bool, message: str, nfev: int) -> BundleResult:
        """A :class:`BundleResult` at the parameters ``x``."""
        cameras, points, poses = self.unpack(x)
        res = self.residual_pixels(x)
        err2 = np.sum(res ** 2, axis=1)
        cam = np.concatenate([self.p_cam, self.b_cam])
        # targets: free points 0..P-1, poses P..P+B-1
        target = np.concatenate([self.p_idx, len(self.points0) + self.b_idx])
        rms_camera = {c.name: float(np.sqrt(err2[cam == i].mean())) if np.any(cam == i)
                      else float("nan") for i, c in enumerate(cameras)}
        seen = np.zeros((len(cameras), len(self.points0) + len(self.poses0)), bool)
        seen[cam, target] = True
        rms_pair = {}
        for a in range(len(cameras)):
            for b in range(a + 1, len(cameras)):
                common = seen[a] & seen[b]
                rows = ((cam == a) | (cam == b)) & common[target]
                if rows.any():
                    rms_pair[(cameras[a].name, cameras[b].name)] = float(
                        np.sqrt(err2[rows].mean()))
        n_p = len(self.p_cam)
        return BundleResult(cameras=cameras, points=points if len(self.points0) else None,
                            poses=poses if len(self.poses0) else None,
                            point_residuals=res[:n_p], pose_residuals=res[n_p:],
                            rms_camera=rms_camera, rms_pair=rms_pair, success=success,
                            message=message, nfev=nfev)


def bundle_adjust(cameras: Sequence[Camera], *, points=None, point_obs=None, poses=None,
                  local_points=None, pose_obs=None, refine_intrinsics=(), fixed_cameras=(0,),
                  fixed_poses=(), loss: str = "soft_l1", f_scale: float = 1.0,
                  max_nfev: int | None = None) -> BundleResult:
    """Refine cameras and targets by minimising the robust reprojection error.

    :class:`BundleProblem` ``(...).solve(loss, f_scale, max_nfev)``: see there and the module
    docstring for the parameters and the gauge.

    Returns
    -------
    BundleResult
    """
    problem = BundleProblem(cameras, points=points, point_obs=point_obs, poses=poses,
                            local_points=local_points, pose_obs=pose_obs,
                            refine_intrinsics=refine_intrinsics, fixed_cameras=fixed_cameras,
                            fixed_poses=fixed_poses)
    return problem.solve(loss=loss, f_scale=f_scale, max_nfev=max_nfev)
