"""Camera extrinsics from the person's 2D keypoints alone (``eetrack calibrate keypoints``).

Given each camera's intrinsics and the subject's joints detected in every camera over a few
seconds of motion (the joints of one instant are corresponding points in every view):

1. the first pair: camera 1 and the camera sharing most detections with it; their relative pose
   from the essential matrix of the undistorted normalised joints (OpenCV ``findEssentialMat``,
   RANSAC, and ``recoverPose``), the baseline of length 1;
2. the joints that pair sees triangulated; every further camera, the one sharing most
   triangulated joints first, posed on them by ``solvePnPRansac`` and the joints triangulated
   again with all posed cameras
   (:func:`eetrack.observation.keypoints.triangulation.triangulate_points`);
3. a bundle adjustment of all cameras and all joints of all frames used, free points, a robust
   loss (:func:`eetrack.calibration.bundle.bundle_adjust`), repeated once without the
   detections it leaves more than :data:`OUTLIER_PX` off (swapped sides, other people); then
   the left/right labels of every view made consistent with the others at those cameras
   (:func:`eetrack.calibration.sync.consistent_labels`: detectors swap sides, seen from
   behind most often) and the adjustment made again;
   :data:`BIAS_ROUNDS` times more, each view's constant keypoint bias is taken off its
   detections and the cameras adjusted again: per camera and joint the median residual
   (BlazePose's keypoints lie off the joint centres by a few centimetres, differently in every
   view), less that camera's mean over the joints (which is its orientation);
4. the world: metres from the stature (the measured segment lengths against the body model's
   at that stature, :class:`eetrack.geometry.body.BodyShape`), Z up along the body's mean
   ankle-to-thorax direction, the floor ``z = 0`` an ankle height (4.5 % of the stature) below
   the ankles' lowest tenth, the origin under the ankles' median, x the floor direction
   camera 1 looks along.

The scale rests on the subject's proportions being the body model's (a few per cent); the
cameras' relative geometry does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from eetrack.calibration.bundle import PointObservations, bundle_adjust
from eetrack.calibration.sync import consistent_labels, subject_joints
from eetrack.geometry.body import LENGTH_JOINTS, REFERENCE_STATURE_M, BodyShape, J
from eetrack.geometry.cameras import Camera
from eetrack.io.keypoints import Keypoints2D
from eetrack.observation.keypoints.triangulation import triangulate_points

__all__ = ["KeypointCalibration", "KeypointCalibrationError", "calibrate_from_keypoints"]

#: fewest joint detections two cameras must share to be posed from each other
MIN_SHARED = 50
#: RANSAC threshold of the essential matrix and of PnP, pixels
RANSAC_PX = 3.0
#: a detection this far from the bundle adjustment's projection is dropped, pixels
OUTLIER_PX = 15.0
#: rounds of the view biases (step 3), and the fewest residuals a bias is measured on
BIAS_ROUNDS, MIN_BIAS_RESIDUALS = 3, 10
#: at most this many frames enter the bundle adjustment (evenly spread)
MAX_FRAMES = 300
#: the ankle joint's height above the floor standing, a fraction of the stature
ANKLE_HEIGHT = 0.045
#: the segment lengths the scale is measured on
SCALE_SEGMENTS = ("torso", "l_thigh", "r_thigh", "l_shin", "r_shin", "l_upperarm", "r_upperarm",
                  "l_forearm", "r_forearm", "hip_width")


class KeypointCalibrationError(ValueError):
    """Keypoints that cannot calibrate the cameras; the message names the camera and why."""


@dataclass(frozen=True)
class KeypointCalibration:
    """Cameras calibrated from keypoints, and how well they fit.

    Attributes
    ----------
    cameras : list of Camera
        Metres, Z up, floor at z = 0.
    rms_px : dict of str to float
        Per camera, the RMS reprojection error of its kept detections, pixels.
    frames : ndarray of shape (F,), int
        The frames used.
    points : ndarray of shape (F, 15, 3)
        The joints of those frames in the new world, metres (NaN where not triangulated).
    scale_m : float
        Metres per unit of the first pair's baseline.
    """

    cameras: list[Camera]
    rms_px: dict
    frames: np.ndarray
    points: np.ndarray
    scale_m: float


def _relative_pose(a: Camera, b: Camera, xa: np.ndarray, xb: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Camera b's ``(R, t)`` in camera a's frame from shared pixels (N, 2), ``|t| = 1``."""
    na, nb = a.undistort_pixels(xa), b.undistort_pixels(xb)
    threshold = RANSAC_PX / (0.5 * (a.focal_px + b.focal_px))
    E, inliers = cv2.findEssentialMat(na, nb, np.eye(3), method=cv2.RANSAC, prob=0.9999,
                                      threshold=threshold)
    if E is None or E.shape != (3, 3):
        raise KeypointCalibrationError(f"cameras {a.name!r} and {b.name!r}: no essential "
                                       "matrix fits their keypoints (too little motion?)")
    _, R, t, _ = cv2.recoverPose(E, na, nb, np.eye(3), mask=inliers)
    return R, t.ravel() / np.linalg.norm(t)


def _posed(camera: Camera, R: np.ndarray, t: np.ndarray) -> Camera:
    return Camera(camera.name, camera.size, camera.K, camera.dist, R, t)


def _triangulated(xy: np.ndarray, conf: np.ndarray, cameras: list[Camera | None]) -> np.ndarray:
    """Joints (T, 15, 3) triangulated from the posed cameras (NaN elsewhere)."""
    used = [c for c, cam in enumerate(cameras) if cam is not None]
    T, _, K, _ = xy.shape
    flat = xy[:, used].transpose(1, 0, 2, 3).reshape(len(used), T * K, 2)
    weights = conf[:, used].transpose(1, 0, 2).reshape(len(used), T * K)
    result = triangulate_points(flat, weights,
                                [cameras[c] for c in used], max_error_px=4 * RANSAC_PX)
    return result.points.reshape(T, K, 3)


def _pnp(camera: Camera, points: np.ndarray, pixels: np.ndarray) -> Camera:
    """``camera`` posed on world points (N, 3) seen at pixels (N, 2)."""
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(points, pixels, camera.K, camera.dist,
                                                 reprojectionError=2 * RANSAC_PX,
                                                 iterationsCount=500, confidence=0.9999)
    if not ok or inliers is None or len(inliers) < 6:
        raise KeypointCalibrationError(f"camera {camera.name!r}: its keypoints fit no pose "
                                       "of the triangulated joints")
    return _posed(camera, cv2.Rodrigues(rvec)[0], tvec.ravel())


def _initial(xy: np.ndarray, conf: np.ndarray, intrinsics: list[Camera]) -> list[Camera]:
    """Every camera posed in the first's frame (steps 1-2 of the module docstring)."""
    C = len(intrinsics)
    seen = np.isfinite(xy).all(axis=-1)  # (T, C, 15)
    shared = [int((seen[:, 0] & seen[:, c]).sum()) for c in range(C)]
    partner = int(np.argmax(shared[1:])) + 1
    if shared[partner] < MIN_SHARED:
        raise KeypointCalibrationError(
            f"camera {intrinsics[0].name!r} shares {shared[partner]} joint detections with any "
            f"other camera, need {MIN_SHARED}")
    both = seen[:, 0] & seen[:, partner]
    R, t = _relative_pose(intrinsics[0], intrinsics[partner], xy[:, 0][both], xy[:, partner][both])
    cameras: list[Camera | None] = [None] * C
    cameras[0] = _posed(intrinsics[0], np.eye(3), np.zeros(3))
    cameras[partner] = _posed(intrinsics[partner], R, t)
    while any(cam is None for cam in cameras):
        points = _triangulated(xy, conf, cameras)
        known = np.isfinite(points).all(axis=-1)
        counts = {c: int((known & seen[:, c]).sum()) for c in range(C) if cameras[c] is None}
        c = max(counts, key=counts.get)
        if counts[c] < MIN_SHARED:
            raise KeypointCalibrationError(
                f"camera {intrinsics[c].name!r}: sees {counts[c]} of the triangulated joints, "
                f"need {MIN_SHARED}")
        use = known & seen[:, c]
        cameras[c] = _pnp(intrinsics[c], points[use], xy[:, c][use])
    return cameras


def _bundle(xy: np.ndarray, conf: np.ndarray, cameras: list[Camera]):
    """Step 3: the bundle adjustments, the labels made consistent, the view biases taken off."""
    result, _ = _adjusted(xy, conf, cameras)
    xy = consistent_labels(xy, conf, result.cameras, np.zeros(len(cameras)))
    conf = np.where(np.isfinite(xy).all(axis=-1), conf, 0.0)
    return _adjusted(xy, conf, result.cameras, BIAS_ROUNDS)


def _adjusted(xy: np.ndarray, conf: np.ndarray, cameras: list[Camera], bias_rounds: int = 0):
    """The bundle adjustment over the frames' joints, once more without outliers.

    Then ``bias_rounds`` times: the view biases (step 3) taken off and adjusted again.
    """
    points = _triangulated(xy, conf, cameras)
    keep = np.isfinite(points).all(axis=-1)  # (T, 15)
    index = -np.ones(keep.shape, int)
    index[keep] = np.arange(keep.sum())
    seen = np.isfinite(xy).all(axis=-1) & keep[:, None, :]  # (T, C, 15)
    t_, c_, j_ = np.nonzero(seen)
    obs = PointObservations(c_, index[t_, j_], xy[t_, c_, j_])
    result = bundle_adjust(cameras, points=points[keep], point_obs=obs, loss="soft_l1",
                           f_scale=RANSAC_PX)
    good = np.linalg.norm(result.point_residuals, axis=1) <= OUTLIER_PX
    c_, j_, pixels, points_of = c_[good], j_[good], xy[t_, c_, j_][good], index[t_, j_][good]
    bias = np.zeros((*xy.shape[1:3], 2))  # (C, 15, 2), pixels
    for k in range(bias_rounds + 1):
        if k:
            bias += _view_biases(-result.point_residuals, c_, j_, bias.shape)
        result = bundle_adjust(result.cameras, points=result.points, point_obs=PointObservations(
            c_, points_of, pixels - bias[c_, j_]), loss="soft_l1", f_scale=RANSAC_PX)
    joints = np.full((*keep.shape, 3), np.nan)
    joints[keep] = result.points
    return result, joints


def _view_biases(residuals: np.ndarray, cameras: np.ndarray, joints: np.ndarray,
                 shape: tuple[int, int, int]) -> np.ndarray:
    """Per camera and joint (C, 15, 2) the median of ``observed - projected`` residuals (M, 2).

    Less each camera's mean over its joints (a shift of all of a view's keypoints is its
    orientation, the cameras' to find); 0 where fewer than :data:`MIN_BIAS_RESIDUALS`.
    """
    bias, counted = np.zeros(shape), np.zeros(shape[:2], bool)
    for c, j in {(int(c), int(j)) for c, j in zip(cameras, joints, strict=True)}:
        mine = (cameras == c) & (joints == j)
        if mine.sum() >= MIN_BIAS_RESIDUALS:
            bias[c, j], counted[c, j] = np.median(residuals[mine], axis=0), True
    for c in range(shape[0]):
        if counted[c].any():
            bias[c, counted[c]] -= bias[c, counted[c]].mean(axis=0)
    return bias


def _scale(joints: np.ndarray, stature_m: float) -> float:
    """Metres per unit: the body model's lengths at ``stature_m`` over the measured ones."""
    model = BodyShape().lengths
    measured, expected = 0.0, 0.0
    for name in SCALE_SEGMENTS:
        a, b = LENGTH_JOINTS[name]
        d = np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1)
        d = d[np.isfinite(d)]
        if d.size:
            measured += float(np.median(d))
            expected += model[name] * stature_m / REFERENCE_STATURE_M
    if measured <= 0:
        raise KeypointCalibrationError("no segment of the body could be measured for the scale")
    return expected / measured


def _world(joints: np.ndarray, cameras: list[Camera], stature_m: float
           ) -> tuple[float, np.ndarray, np.ndarray]:
    """Step 4: ``(s, Rw, origin)`` of ``X_new = s Rw (X - origin)``."""
    s = _scale(joints, stature_m)
    ankles = 0.5 * (joints[:, J["l_ankle"]] + joints[:, J["r_ankle"]])
    up = joints[:, J["thorax"]] - ankles
    up = up[np.isfinite(up).all(axis=-1)]
    if len(up) == 0:
        raise KeypointCalibrationError("the ankles and the thorax were never triangulated in "
                                       "the same frame: no floor")
    z = np.mean(up / np.linalg.norm(up, axis=-1, keepdims=True), axis=0)
    z /= np.linalg.norm(z)
    look = cameras[0].R[2]  # camera 1's optical axis in the world
    x = look - (look @ z) * z
    if np.linalg.norm(x) < 1e-6:  # camera 1 looks straight down: its image x axis
        x = cameras[0].R[0] - (cameras[0].R[0] @ z) * z
    x /= np.linalg.norm(x)
    Rw = np.stack([x, np.cross(z, x), z])
    feet = np.concatenate([joints[:, J["l_ankle"]], joints[:, J["r_ankle"]]])
    feet = feet[np.isfinite(feet).all(axis=-1)]
    heights = feet @ z
    floor = np.percentile(heights, 10) - ANKLE_HEIGHT * stature_m / s
    centre = np.median(feet, axis=0)
    origin = centre - (centre @ z - floor) * z
    return s, Rw, origin


def calibrate_from_keypoints(keypoints: Keypoints2D, intrinsics: list[Camera],
                             stature_m: float) -> KeypointCalibration:
    """The cameras' extrinsics from the person's keypoints (see the module docstring).

    Parameters
    ----------
    keypoints : Keypoints2D
        Of the cameras, synchronised, in pixels of ``intrinsics``.
    intrinsics : list of Camera
        Each camera's intrinsics and image size (its extrinsics are ignored); the first is
        the reference of the first pair and of the x axis.
    stature_m : float
        The subject's height (the metric scale).

    Returns
    -------
    KeypointCalibration

    Raises
    ------
    KeypointCalibrationError
        Naming the camera that shares too few keypoints with the others or cannot be posed.
    """
    names = [c.name for c in intrinsics]
    if len(intrinsics) < 2:
        raise KeypointCalibrationError(f"need at least two cameras, got {names}")
    if list(keypoints.camera_names) != names:
        raise KeypointCalibrationError(f"keypoints of cameras {list(keypoints.camera_names)}, "
                                       f"intrinsics of {names}")
    xy, conf = subject_joints(keypoints)
    frames = np.unique(np.linspace(0, keypoints.n_frames - 1,
                                   min(MAX_FRAMES, keypoints.n_frames)).round().astype(int))
    xy, conf = xy[frames], conf[frames]
    result, joints = _bundle(xy, conf, _initial(xy, conf, intrinsics))
    s, Rw, origin = _world(joints, result.cameras, stature_m)
    cameras = [Camera(c.name, c.size, c.K, c.dist, c.R @ Rw.T, s * (c.R @ origin + c.t))
               for c in result.cameras]
    return KeypointCalibration(cameras, result.rms_camera, frames,
                               s * (joints - origin) @ Rw.T, s)
