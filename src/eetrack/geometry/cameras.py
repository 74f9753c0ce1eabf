"""Calibrated pinhole cameras with OpenCV lens distortion.

Convention (OpenCV, anipose, Pose2Sim): a world point X (metres, world Z up) maps to camera
coordinates ``x_cam = R @ X + t``; the normalised image point ``(x, y) = x_cam[:2] / x_cam[2]`` is
distorted with the Brown-Conrady model

    r2 = x^2 + y^2,  radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
    x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y

and mapped to pixels with the intrinsic matrix K (which may carry a skew term K[0, 1]).
Pixel (0, 0) is the centre of the top-left pixel, as in OpenCV.

Readers and writers for calibration files live in :mod:`eetrack.io.calibration`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit, prange

from eetrack.fixed_order import transform_points
from eetrack.threads import parallel_chunks

__all__ = ["Camera", "project_point"]


#: fewer points than this are projected in the calling thread (a parallel launch costs more)
PARALLEL_MIN_POINTS = 4096


@njit(cache=True, nogil=True, parallel=True)
def _project_parallel(points, R, t, dist, K, pix, depth, n_chunks):
    """:func:`_project_points` of ``n_chunks`` chunks of the points in numba's threads."""
    N = points.shape[0]
    for chunk in prange(n_chunks):
        _project_points(points, R, t, dist, K, pix, depth, chunk * N // n_chunks,
                        (chunk + 1) * N // n_chunks)


@njit(cache=True, nogil=True)
def _project_points(points, R, t, dist, K, pix, depth, first, stop):
    """Pixels (N, 2) and depths (N,) of world points (N, 3), the model of the module docstring.

    Points ``first`` to ``stop - 1``, each by :func:`project_point`.
    """
    for i in range(first, stop):
        pix[i, 0], pix[i, 1], depth[i] = project_point(points[i, 0], points[i, 1],
                                                       points[i, 2], R, t, dist, K)


@njit(cache=True, inline="always")
def project_point(wx, wy, wz, R, t, dist, K):
    """Pixel ``(u, v)`` and depth of the world point ``(wx, wy, wz)``: the module's model.

    ``x_cam = R X + t``, the distortion, then K; a depth within 1e-9 m of 0 is divided as
    1e-9. For compiled callers (:meth:`Camera.project` is this for arrays).

    Returns
    -------
    u, v, z : float
    """
    xc = wx * R[0, 0] + wy * R[0, 1] + wz * R[0, 2] + t[0]
    yc = wx * R[1, 0] + wy * R[1, 1] + wz * R[1, 2] + t[1]
    z = wx * R[2, 0] + wy * R[2, 1] + wz * R[2, 2] + t[2]
    zsafe = 1e-9 if abs(z) < 1e-9 else z
    x, y = xc / zsafe, yc / zsafe
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2], z


def _frozen_array(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"camera {name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"camera {name} contains non-finite values: {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera.

    Parameters
    ----------
    name : str
        Camera name (the folder name of its images in a sequence).
    size : tuple of int
        Image ``(width, height)`` in pixels.
    K : ndarray of shape (3, 3)
        Intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    dist : ndarray of shape (5,)
        Distortion ``(k1, k2, p1, p2, k3)``; a 4-vector is padded with ``k3 = 0``.
    R : ndarray of shape (3, 3)
        Rotation world -> camera.
    t : ndarray of shape (3,)
        Translation world -> camera, metres.
    """

    name: str
    size: tuple[int, int]
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        size = tuple(int(v) for v in np.asarray(self.size).ravel())
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(f"camera {self.name!r}: size must be (width, height) > 0, got {size}")
        object.__setattr__(self, "size", size)
        K = _frozen_array(self.K, (3, 3), f"{self.name!r} matrix K")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or not np.array_equal(K[2], [0, 0, 1]):
            raise ValueError(f"camera {self.name!r}: matrix K must be [[fx, s, cx], [0, fy, cy], "
                             f"[0, 0, 1]] with fx, fy > 0, got {K.tolist()}")
        object.__setattr__(self, "K", K)
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if dist.shape[0] == 4:
            dist = np.concatenate([dist, [0.0]])
        object.__setattr__(self, "dist", _frozen_array(dist, (5,), f"{self.name!r} distortion"))
        R = _frozen_array(self.R, (3, 3), f"{self.name!r} rotation R")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError(f"camera {self.name!r}: R is not a rotation matrix")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", _frozen_array(np.ravel(self.t), (3,), f"{self.name!r} t"))

    # ------------------------------------------------------------------ geometry
    @property
    def width(self) -> int:
        """Image width, pixels."""
        return self.size[0]

    @property
    def height(self) -> int:
        """Image height, pixels."""
        return self.size[1]

    @property
    def focal_px(self) -> float:
        """Mean focal length ``(fx + fy) / 2`` in pixels."""
        return 0.5 * (self.K[0, 0] + self.K[1, 1])

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in world coordinates, ``-R^T t``, shape (3,)."""
        return -self.R.T @ self.t

    @property
    def rvec(self) -> np.ndarray:
        """Rodrigues vector of R, shape (3,)."""
        return cv2.Rodrigues(self.R)[0].ravel()

    @classmethod
    def from_rvec(cls, name, size, K, dist, rvec, t) -> Camera:
        """Build a camera from a Rodrigues rotation vector (world -> camera)."""
        R = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]
        return cls(name=name, size=size, K=K, dist=dist, R=R, t=t)

    @classmethod
    def look_at(cls, name, size, focal_px, eye, target, up=(0.0, 0.0, 1.0), dist=None) -> Camera:
        """A camera at ``eye`` looking at ``target`` with the world ``up`` pointing up in the image.

        Parameters
        ----------
        focal_px : float
            Focal length in pixels (fx = fy); the principal point is the image centre.
        eye, target : array_like of shape (3,)
            Camera centre and a point on the optical axis, metres.
        """
        eye = np.asarray(eye, float)
        z = np.asarray(target, float) - eye
        z /= np.linalg.norm(z)
        x = np.cross(z, np.asarray(up, float))
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        w, h = size
        K = np.array([[focal_px, 0, (w - 1) / 2], [0, focal_px, (h - 1) / 2], [0, 0, 1]])
        return cls(name=name, size=size, K=K, dist=np.zeros(5) if dist is None else dist,
                   R=R, t=-R @ eye)

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """Camera coordinates of world points.

        Parameters
        ----------
        points : ndarray of shape (..., 3)

        Returns
        -------
        ndarray of shape (..., 3)
        """
        return transform_points(points, self.R, self.t)  # not @: BLAS (issue #15)

    def project(self, points: np.ndarray, return_depth: bool = False):
        """Project world points to pixels with lens distortion.

        Compiled (:func:`_project_points`), the model of the module docstring evaluated in the
        order written there, without BLAS (issue #15); from :data:`PARALLEL_MIN_POINTS` points
        on, in chunks in numba's threads (the same bits).

        Parameters
        ----------
        points : ndarray of shape (..., N, 3) or (..., 3)
            World points, metres.
        return_depth : bool
            Also return the depth (camera z) of every point.

        Returns
        -------
        pixels : ndarray of shape (..., 2)
        depth : ndarray of shape (...,), only with ``return_depth``
            Points behind the camera have depth <= 0; their pixels are meaningless.
        """
        points = np.asarray(points, dtype=np.float64)
        flat = np.ascontiguousarray(points.reshape(-1, 3))
        pix = np.empty((flat.shape[0], 2))
        N = flat.shape[0]
        z = np.empty(N)
        chunks = parallel_chunks(N, PARALLEL_MIN_POINTS)
        if chunks:  # the same bits in chunks
            _project_parallel(flat, self.R, self.t, self.dist, self.K, pix, z, chunks)
        else:
            _project_points(flat, self.R, self.t, self.dist, self.K, pix, z, 0, N)
        pix = pix.reshape(*points.shape[:-1], 2)
        return (pix, z.reshape(points.shape[:-1])) if return_depth else pix

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Normalised, undistorted image coordinates of pixels, shape (..., 2) -> (..., 2)."""
        pts = np.array(pixels, dtype=np.float64).reshape(-1, 1, 2)
        K = self.K.copy()
        if K[0, 1] != 0.0:  # OpenCV ignores the skew: remove it, u = fx x + s y + cx
            pts[..., 0] -= K[0, 1] * (pts[..., 1] - K[1, 2]) / K[1, 1]
            K[0, 1] = 0.0
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
            und = cv2.undistortPointsIter(pts, K, self.dist, None, None, criteria)
        else:  # OpenCV 5 dropped undistortPointsIter; undistortPoints takes the criteria
            und = cv2.undistortPoints(pts, K, self.dist, None, None, None, criteria)
        return und.reshape(np.shape(pixels))

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit viewing rays in world coordinates through pixels.

        Parameters
        ----------
        pixels : ndarray of shape (..., 2)

        Returns
        -------
        ndarray of shape (..., 3)
            Unit directions from :attr:`centre`; ``centre + s * ray`` projects to the pixel.
        """
        xy = self.undistort_pixels(pixels)
        d_cam = np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)
        d = d_cam @ self.R  # R^T d_cam, row-vector form
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def unproject(self, pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """World points at camera depth ``depth`` behind pixels (inverse of :meth:`project`).

        Parameters
        ----------
        pixels : ndarray of shape (..., 2)
        depth : ndarray of shape (...,)
            Camera z, metres.

        Returns
        -------
        ndarray of shape (..., 3)
        """
        xy = self.undistort_pixels(pixels)
        xc = np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1) * np.asarray(
            depth)[..., None]
        return (xc - self.t) @ self.R

    def in_image(self, pixels: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether pixels lie inside the image (by ``margin`` pixels), shape (..., 2) -> (...,)."""
        w, h = self.size
        u, v = pixels[..., 0], pixels[..., 1]
        return (u >= -0.5 + margin) & (u <= w - 0.5 - margin) & (v >= -0.5 + margin) & (
            v <= h - 0.5 - margin)

    def scaled(self, factor: float) -> Camera:
        """The same camera for images resized by ``factor`` (pixel centres kept consistent)."""
        S = np.diag([factor, factor, 1.0])
        K = S @ self.K
        K[0, 2] = (self.K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * factor - 0.5
        size = (round(self.size[0] * factor), round(self.size[1] * factor))
        return Camera(self.name, size, K, self.dist, self.R, self.t)
