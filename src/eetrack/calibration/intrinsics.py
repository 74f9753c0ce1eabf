"""Single-camera intrinsics from the board's views, and every view's board pose.

:func:`cv2.calibrateCameraExtended` on at most :data:`MAX_VIEWS` views (evenly spread over the
recording), pinhole plus ``k1, k2, p1, p2`` (``k3 = 0``); views whose error is far above the
others' (a misdetection) are dropped and the calibration repeated once. Then every view's pose,
``camera_from_board``, by :func:`cv2.solvePnP` (IPPE, refined by Levenberg-Marquardt).

Degenerate input is refused with the camera's name: too few views, views that are all nearly
fronto-parallel (the focal length is then not observable), or a fit so poor that the board's
specification cannot match the printed board.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from eetrack.calibration.detect import CalibrationFailed, CameraDetections
from eetrack.geometry.boards import Board
from eetrack.geometry.cameras import Camera

__all__ = ["MAX_VIEWS", "MIN_TILT_DEG", "MIN_VIEWS", "Intrinsics", "calibrate_intrinsics",
           "view_poses"]

#: fewer views of the board than this cannot give a camera's intrinsics
MIN_VIEWS = 5
#: at most this many views go into cv2.calibrateCamera (it is slow on hundreds)
MAX_VIEWS = 60
#: some view must tilt the board by at least this much against the image plane
MIN_TILT_DEG = 15.0
#: a camera whose intrinsic fit is worse than this (pixels RMS) has a wrong board or bad images
MAX_RMS_PX = 3.0
#: the focal length's standard deviation, relative, above which the views are degenerate
MAX_FOCAL_STD = 0.01


@dataclass(frozen=True)
class Intrinsics:
    """One camera's intrinsic calibration.

    Attributes
    ----------
    camera : Camera
        ``R = I``, ``t = 0``.
    rms_px : float
        RMS reprojection error of the views used.
    views_used : int
        Views that went into the calibration.
    views_dropped : list of int
        Frames dropped as outliers.
    focal_std : float
        Standard deviation of ``fx``, relative (from OpenCV's estimate).
    """

    camera: Camera
    rms_px: float
    views_used: int
    views_dropped: list
    focal_std: float


def _calibrate(board: Board, det: CameraDetections, views: list[int]):
    objects = [board.corners[det.ids[v]].astype(np.float32) for v in views]
    images = [det.pixels[v].astype(np.float32).reshape(-1, 1, 2) for v in views]
    flags = cv2.CALIB_FIX_K3
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, K, dist, rvecs, _, std, _, per_view = cv2.calibrateCameraExtended(
        objects, images, det.size, None, None, flags=flags, criteria=criteria)
    return rms, K, dist.ravel(), rvecs, std.ravel(), per_view.ravel()


def _tilt_deg(rvecs) -> np.ndarray:
    """Angles between the board's normal and the optical axis, degrees."""
    normals = np.array([cv2.Rodrigues(r)[0][:, 2] for r in rvecs])
    return np.rad2deg(np.arccos(np.clip(np.abs(normals[:, 2]), 0, 1)))


def calibrate_intrinsics(board: Board, det: CameraDetections) -> Intrinsics:
    """The intrinsics of one camera from its views of the board.

    Raises
    ------
    CalibrationFailed
        Fewer than :data:`MIN_VIEWS` views, no view tilted by :data:`MIN_TILT_DEG`, a focal
        length known to worse than :data:`MAX_FOCAL_STD`, or an RMS above :data:`MAX_RMS_PX`.
    """
    n = len(det.frames)
    if n < MIN_VIEWS:
        raise CalibrationFailed(
            f"camera {det.name}: the board was found in {n} of {det.n_frames} frames; its "
            f"intrinsics need at least {MIN_VIEWS} views at different tilts")
    views = list(np.unique(np.linspace(0, n - 1, min(n, MAX_VIEWS)).round().astype(int)))
    rms, K, dist, rvecs, std, per_view = _calibrate(board, det, views)
    bad = per_view > max(1.0, 4.0 * np.median(per_view))
    dropped = [det.frames[views[i]] for i in np.flatnonzero(bad)]
    if bad.any() and (~bad).sum() >= MIN_VIEWS:
        views = [v for v, b in zip(views, bad, strict=True) if not b]
        rms, K, dist, rvecs, std, per_view = _calibrate(board, det, views)
    else:
        dropped = []
    tilt = _tilt_deg(rvecs)
    if tilt.max() < MIN_TILT_DEG:
        raise CalibrationFailed(
            f"camera {det.name}: degenerate views: the board is never tilted by more than "
            f"{tilt.max():.0f} degrees against the image (all {len(views)} views nearly "
            f"fronto-parallel); the focal length needs views tilted by {MIN_TILT_DEG:.0f} "
            "degrees or more")
    focal_std = float(std[0] / K[0, 0])
    if rms > MAX_RMS_PX:
        raise CalibrationFailed(
            f"camera {det.name}: the board's corners fit a camera only to {rms:.1f} px RMS: "
            "does --board (squares, markers, dictionary) match the printed board, and are the "
            "images sharp?")
    if not np.isfinite(focal_std) or focal_std > MAX_FOCAL_STD:
        raise CalibrationFailed(
            f"camera {det.name}: degenerate views: the focal length is known only to "
            f"{100 * focal_std:.1f} % from {len(views)} views; show the board at more "
            "distances and tilts")
    camera = Camera(det.name, det.size, K, np.concatenate([dist[:4], [0.0]]))
    return Intrinsics(camera, float(rms), len(views), dropped, focal_std)


def view_poses(board: Board, det: CameraDetections, camera: Camera) -> np.ndarray:
    """``camera_from_board`` of every view, shape (V, 4, 4) (IPPE, then LM)."""
    poses = np.empty((len(det.frames), 4, 4))
    for v in range(len(det.frames)):
        obj = board.corners[det.ids[v]]
        img = det.pixels[v].reshape(-1, 1, 2)
        _, rvec, tvec = cv2.solvePnP(obj, img, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE)
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.K, camera.dist, rvec, tvec)
        poses[v] = np.eye(4)
        poses[v, :3, :3] = cv2.Rodrigues(rvec)[0]
        poses[v, :3, 3] = tvec.ravel()
    return poses
