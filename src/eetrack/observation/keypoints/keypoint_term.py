r"""The keypoint term of the likelihood: the model's joints against each camera's 2D detections.

eetrack's addition to the paper's image evidence (eq. 4 and the silhouette term): a 2D keypoint
detector (OpenPose, MediaPipe BlazePose, ...) gives, per camera, pixel positions ``u_kj`` of the
15 joints with confidences ``c_kj``. For a pose with joints ``X_j`` projected to ``pi_k(X_j)``,

.. math::

    \log P(u | x) = -w \sum_k \frac{\sum_j c_{kj} \rho(|\pi_k(X_j) - u_{kj}| / \sigma_k)}
                                   {\sum_j c_{kj}},
    \qquad \rho(r) = \log(1 + r^2),

with ``sigma_k`` a fixed fraction of camera k's image height, a Cauchy (Lorentzian) residual:
quadratic near the detection, logarithmic far from it, so a
wrong detection (a swapped limb, a bystander's hand) costs a bounded amount and cannot drag the
pose away while the other joints and the edges disagree with it. Each camera's term is the
confidence-weighted mean over its joints, so a camera counts as much as one camera of eq. (3)
whatever the number of joints it detected; joints under ``min_confidence`` and joints behind the
camera are left out. The detector's confidence already falls for joints it cannot see well
(occluded, blurred), which is the visibility weighting.

The term is compiled (:func:`_log_likelihoods`): many poses in numba's threads, each summed in a
fixed order (cameras, then joints), with the C library's ``log1p``. NumPy's ``log1p`` takes an
AVX-512 loop on CPUs that have it, whose last bits differ from its AVX2 loop's, and a particle
filter amplifies such a difference into another trajectory. :meth:`KeypointObservation.reference`
is the NumPy formula, for the tests.

Systematic offsets between a detector's keypoints and the model's joints (detected hips sit
lateral and low of the joint centres, :mod:`eetrack.io.keypoints`) do not bias the tracker when
the body's segment lengths are measured on the same detections (the automatic start does), since
the model's joints are then defined as the detector defines them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from eetrack.config.configfile import check_fields
from eetrack.geometry.cameras import PARALLEL_MIN_POINTS, Camera, project_point
from eetrack.io.keypoints import KeypointError, Keypoints2D, to_joints15
from eetrack.observation.keypoints.people import triangulate_sequence
from eetrack.threads import parallel_chunks

__all__ = ["KeypointConfig", "KeypointObservation", "SubjectKeypoints", "subject_keypoints"]


@dataclass(frozen=True)
class KeypointConfig:
    """Parameters of the keypoint term.

    Attributes
    ----------
    weight : float
        ``w`` (0 switches the term off).
    sigma_height_fraction : float
        ``sigma``, the scale of the robust residual, as a fraction of each camera's image height
        (0.01: 10 px in a 1000-px-high image): a detector's errors grow with the resolution.
    min_confidence : float
        Detections below it are ignored.
    """

    weight: float = 10.0
    sigma_height_fraction: float = 0.01
    min_confidence: float = 0.3

    def __post_init__(self):
        check_fields(self, nonnegative=("weight",), positive=("sigma_height_fraction",),
                     probabilities=("min_confidence",))


@dataclass(frozen=True, eq=False)
class KeypointObservation:
    """The keypoint term of one frame; call it with joints (P, J, 3) to get (P,) log-likelihoods.

    Attributes
    ----------
    cameras : list of Camera
        C cameras.
    xy : ndarray of shape (C, J, 2)
        Detected joint positions, pixels (NaN where none): the 15 joints, or the
        :meth:`subset` of some.
    confidence : ndarray of shape (C, J)
        Their confidences (0 where none).
    config : KeypointConfig
    """

    cameras: list[Camera]
    xy: np.ndarray
    confidence: np.ndarray
    config: KeypointConfig

    @property
    def weights(self) -> np.ndarray:
        """(C, J) the confidences kept (0 below ``min_confidence`` or without a detection)."""
        keep = (self.confidence >= self.config.min_confidence) & np.all(np.isfinite(self.xy), -1)
        return np.where(keep, self.confidence, 0.0)

    def subset(self, joints: np.ndarray) -> KeypointObservation:
        """The term of some joints only: call it with joints of shape (P, len(joints), 3).

        Parameters
        ----------
        joints : ndarray of shape (J,) int
            Indices of the 15 joints (the limb filters pass their two joints).
        """
        idx = np.asarray(joints, dtype=np.int64)
        return KeypointObservation(self.cameras, self.xy[:, idx], self.confidence[:, idx],
                                   self.config)

    @property
    def active(self) -> bool:
        """Whether the term has any effect in this frame."""
        return self.config.weight > 0 and bool(self.weights.any())

    def residuals(self, joints: np.ndarray) -> np.ndarray:
        """Pixel distances between the projected joints and the detections.

        Parameters
        ----------
        joints : ndarray of shape (P, J, 3)

        Returns
        -------
        ndarray of shape (P, C, J)
            NaN where there is no detection or the joint is behind the camera.
        """
        joints = np.asarray(joints, dtype=np.float64)
        out = np.empty((joints.shape[0], len(self.cameras), joints.shape[1]))
        for c, cam in enumerate(self.cameras):
            pixels, depth = cam.project(joints, return_depth=True)
            r = np.linalg.norm(pixels - self.xy[c], axis=-1)
            out[:, c] = np.where(depth > 0, r, np.nan)
        return out

    @property
    def sigma_px(self) -> np.ndarray:
        """(C,) the residual scale ``sigma_k`` of every camera, pixels."""
        return self.config.sigma_height_fraction * np.array([c.height for c in self.cameras],
                                                            dtype=np.float64)

    def __call__(self, joints: np.ndarray) -> np.ndarray:
        """``log P(u | x)`` of P poses (module docstring).

        Parameters
        ----------
        joints : ndarray of shape (P, J, 3)

        Returns
        -------
        ndarray of shape (P,)
        """
        joints = np.ascontiguousarray(joints, dtype=np.float64)
        cams = self.cameras
        P = joints.shape[0]
        out = np.zeros(P)
        args = (joints, np.stack([c.R for c in cams]), np.stack([c.t for c in cams]),
                np.stack([c.dist for c in cams]), np.stack([c.K for c in cams]),
                np.ascontiguousarray(self.xy, dtype=np.float64),
                np.ascontiguousarray(self.weights, dtype=np.float64), self.sigma_px,
                float(self.config.weight), out)
        chunks = parallel_chunks(P * joints.shape[1], PARALLEL_MIN_POINTS)
        if chunks:  # the same bits
            _log_likelihoods_parallel(*args, chunks)
        else:  # a limb filter's 100 x 2 joints: a parallel launch would cost more
            _log_likelihoods(*args, 0, P)
        return out

    def reference(self, joints: np.ndarray) -> np.ndarray:
        """:meth:`__call__` in NumPy (for the tests; its ``log1p`` depends on the CPU)."""
        w = self.weights  # (C, J)
        r = self.residuals(joints)
        w = np.where(np.isfinite(r), w, 0.0)  # (P, C, J)
        rho = np.log1p(np.square(np.nan_to_num(r) / self.sigma_px[:, None]))
        total = w.sum(axis=-1)
        per_camera = np.divide((w * rho).sum(axis=-1), total, out=np.zeros_like(total),
                               where=total > 0)
        return -self.config.weight * per_camera.sum(axis=-1)


@njit(cache=True, nogil=True)
def _log_likelihoods(joints, R, t, dist, K, xy, weights, sigma, weight, out, first, stop):
    """The keypoint term of the poses ``first`` to ``stop - 1``, each summed in a fixed order.

    Cameras, then joints; the same bits whichever poses a call covers.

    Parameters
    ----------
    joints : ndarray of shape (P, J, 3)
    R, t, dist, K : ndarray of shape (C, 3, 3), (C, 3), (C, 5), (C, 3, 3)
        The cameras (:func:`eetrack.geometry.cameras.project_point`).
    xy : ndarray of shape (C, J, 2)
        Detections (NaN where none).
    weights : ndarray of shape (C, J)
        Confidences kept (:attr:`KeypointObservation.weights`).
    sigma : ndarray of shape (C,)
    weight : float
        ``w``.
    out : ndarray of shape (P,), zeros
        Receives ``log P(u | x)``.
    first, stop : int
    """
    n_joints = joints.shape[1]
    for c in range(xy.shape[0]):
        Rc, tc, dc, Kc = R[c], t[c], dist[c], K[c]  # views once per camera, not per pose
        for p in range(first, stop):
            seen, acc = 0.0, 0.0
            for j in range(n_joints):
                u, v, z = project_point(joints[p, j, 0], joints[p, j, 1], joints[p, j, 2], Rc,
                                        tc, dc, Kc)
                dx, dy = u - xy[c, j, 0], v - xy[c, j, 1]
                r = np.sqrt(dx * dx + dy * dy)
                if weights[c, j] == 0.0 or not z > 0.0 or not np.isfinite(r):
                    continue
                r = r / sigma[c]
                seen += weights[c, j]
                acc += weights[c, j] * np.log1p(r * r)
            if seen > 0.0:
                out[p] += acc / seen
    for p in range(first, stop):
        out[p] *= -weight


@njit(cache=True, nogil=True, parallel=True)
def _log_likelihoods_parallel(joints, R, t, dist, K, xy, weights, sigma, weight, out, n_chunks):
    """:func:`_log_likelihoods` of ``n_chunks`` chunks of the poses in numba's threads."""
    P = joints.shape[0]
    for chunk in prange(n_chunks):
        _log_likelihoods(joints, R, t, dist, K, xy, weights, sigma, weight, out,
                         chunk * P // n_chunks, (chunk + 1) * P // n_chunks)


@dataclass(frozen=True, eq=False)
class SubjectKeypoints:
    """The tracked subject's keypoints over the tracked frames: per camera, and triangulated.

    Attributes
    ----------
    frames : ndarray of shape (T,) int
        Sequence frame of every row.
    xy : ndarray of shape (T, C, 15, 2)
        The subject's 15 joints in every camera (the person chosen in each view, left/right
        swaps corrected), pixels; NaN where not detected.
    confidence : ndarray of shape (T, C, 15)
        0 where not detected.
    joints : ndarray of shape (T, 15, 3)
        Triangulated joints, metres; NaN where not triangulated.
    detector : str
    layout : str
        The detections' keypoint layout (:data:`eetrack.io.keypoint_layouts.LAYOUTS`).
    """

    frames: np.ndarray
    xy: np.ndarray
    confidence: np.ndarray
    joints: np.ndarray
    detector: str
    layout: str

    def row(self, t: int) -> int:
        """The row of sequence frame ``t``."""
        rows = np.flatnonzero(self.frames == t)
        if rows.size == 0:
            raise KeyError(f"frame {t} has no keypoints")
        return int(rows[0])

    def observation(self, t: int, cameras: list[Camera], config: KeypointConfig
                    ) -> KeypointObservation:
        """The keypoint term of sequence frame ``t``."""
        r = self.row(t)
        return KeypointObservation(list(cameras), self.xy[r], self.confidence[r], config)

    def report(self) -> dict:
        """Coverage figures for ``report.json``."""
        triangulated = np.all(np.isfinite(self.joints), axis=-1)  # (T, 15)
        return {"detector": self.detector,
                "frames_with_keypoints": int((self.confidence > 0).any(axis=(1, 2)).sum()),
                "mean_triangulated_joints": float(triangulated.sum(axis=1).mean())}


def subject_keypoints(keypoints: Keypoints2D, cameras: list[Camera], frames,
                      min_confidence: float = 0.3) -> SubjectKeypoints:
    """Choose the subject in every view and triangulate its joints, for the given frames.

    Parameters
    ----------
    keypoints : Keypoints2D
        Detections of the whole sequence, cameras in the order of ``cameras``.
    cameras : list of Camera
    frames : sequence of int
        The frames to track.
    min_confidence : float
        Detections below it take no part in the triangulation.

    Returns
    -------
    SubjectKeypoints
    """
    names = [cam.name for cam in cameras]
    if list(keypoints.camera_names) != names:
        raise KeypointError(f"the keypoints are of cameras {list(keypoints.camera_names)} but "
                            f"the calibration has {names}")
    frames = np.asarray(list(frames), dtype=np.int64)
    if frames.max() >= keypoints.n_frames:
        raise KeypointError(f"the keypoints cover {keypoints.n_frames} frames; frame "
                            f"{int(frames.max())} was asked for")
    xy, conf = to_joints15(keypoints)
    tri = triangulate_sequence(xy[frames], conf[frames], cameras, min_confidence=min_confidence)
    return SubjectKeypoints(frames, tri.xy, tri.confidence, tri.joints, keypoints.detector,
                            keypoints.layout)
