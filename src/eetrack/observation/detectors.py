"""2D keypoint detection on a sequence's frames: MediaPipe Pose (BlazePose), fully offline.

BlazePose (Bazarevsky et al., 2020) is Google's single-person pose network: a detector finds the
person, a landmark model regresses 33 keypoints (the ``blazepose_33`` layout of
:mod:`eetrack.io.keypoint_layouts`: face points, shoulders to wrists with three hand points, hips
to ankles with heel and toe) with a visibility per keypoint, which becomes the confidence. In a
video it tracks: the landmarks of one frame give the next frame's region, and the detector runs
again only when the person is lost.

Models and API. The ``mediapipe`` wheel (optional: ``pip install "eetrack[detect]"``, pinned to
0.10.21) ships the detector and the "full" landmark model (``pose_landmark_full.tflite``), so
nothing is downloaded. They are run through the legacy solutions API
(``mediapipe.solutions.pose.Pose``) with ``model_complexity=1``, the bundled model: the newer
Tasks API (``PoseLandmarker``) needs a ``.task`` model bundle that the wheel does not ship, and
complexities 0 (lite) and 2 (heavy) download their models on first use.

One person per image: the most prominent one. Pixel positions are those of the full-resolution
frame whatever the ``scale`` the detector ran at, with pixel centres kept consistent as in
:meth:`eetrack.io.keypoints.Keypoints2D.scaled` (MediaPipe's normalised ``x`` times the width it
saw is a pixel-centre coordinate of the image it saw). Downscaling saves little time: the
networks see fixed-size crops, and on 1088x1920 video a frame costs about 60 ms of CPU at scale 1,
0.5 or 0.25 alike; halving the resolution moves the landmarks by 1-2 pixels.

Caveats:

- BlazePose sometimes swaps left and right for the whole body (it takes the back for the front);
  :func:`eetrack.observation.triangulation.triangulate_joints` detects and undoes such swaps
  against the other views.
- There is no head top: the 15-joint head is missing from these detections
  (:func:`eetrack.io.keypoints.to_joints15`) and is completed downstream.
- Installing the extra pins ``numpy<2`` and brings its own OpenCV build (``opencv-contrib-python``)
  next to ``opencv-python-headless``; both provide the ``cv2`` module.
"""

from __future__ import annotations

import cv2
import numpy as np
from tqdm.auto import tqdm

from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.keypoints import KEYPOINTS_FILE, Keypoints2D, save_keypoints
from eetrack.io.sequence import SequenceFolder

__all__ = ["DETECTORS", "BlazePoseDetector", "DetectorUnavailable", "detect_sequence",
           "detected_keypoints"]

#: The detectors :func:`detect_sequence` can run.
DETECTORS = ("mediapipe",)
#: The one line that tells how to get MediaPipe.
INSTALL_HINT = ('MediaPipe cannot be imported: pip install "eetrack[detect]" (mediapipe 0.10.21, '
                "Python < 3.13; it pins numpy<2 and brings another OpenCV build)")
LAYOUT = "blazepose_33"


class DetectorUnavailable(RuntimeError):
    """A detector whose package cannot be imported; the message says how to install it."""


def _mediapipe_pose():
    """The ``mediapipe.solutions.pose`` module, imported on first use."""
    try:
        from mediapipe.python.solutions import pose
    except ImportError:
        raise DetectorUnavailable(INSTALL_HINT) from None
    return pose


class BlazePoseDetector:
    """MediaPipe Pose (BlazePose, bundled "full" model) on the frames of one camera, in order.

    A context manager: ``with BlazePoseDetector() as detector: detector.detect(image)``. It keeps
    the tracking state of a video, so use one instance per camera and give it the frames in order.

    Parameters
    ----------
    scale : float
        Downscale factor in (0, 1] applied to every image before detection; the results are in
        full-resolution pixels.

    Raises
    ------
    DetectorUnavailable
        If ``mediapipe`` cannot be imported.
    ValueError
        For a ``scale`` outside (0, 1].
    """

    n_keypoints = len(LAYOUTS[LAYOUT])

    def __init__(self, scale: float = 1.0):
        if not 0 < scale <= 1:
            raise ValueError(f"scale must lie in (0, 1], got {scale}")
        self.scale = float(scale)
        self._pose = _mediapipe_pose().Pose(
            static_image_mode=False,  # video: track from frame to frame
            model_complexity=1,  # the bundled model; 0 and 2 would download theirs
            smooth_landmarks=True,
            enable_segmentation=False,
        )

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The keypoints of the person in the next frame.

        Parameters
        ----------
        image : ndarray of shape (H, W, 3), uint8, BGR

        Returns
        -------
        xy : ndarray of shape (33, 2)
            Full-resolution pixels, in the ``blazepose_33`` order; NaN when nobody is detected
            (or where the confidence is 0).
        confidence : ndarray of shape (33,)
            The landmarks' visibilities in [0, 1]; 0 when nobody is detected.
        """
        full = np.array(image.shape[1::-1], dtype=np.float64)  # (W, H)
        if self.scale < 1:
            size = np.maximum(1, np.round(full * self.scale)).astype(int)
            image = cv2.resize(image, tuple(size), interpolation=cv2.INTER_AREA)
        seen = np.array(image.shape[1::-1], dtype=np.float64)
        rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        rgb.flags.writeable = False
        result = self._pose.process(rgb)
        if result.pose_landmarks is None:
            return np.full((self.n_keypoints, 2), np.nan), np.zeros(self.n_keypoints)
        landmarks = np.array([(p.x, p.y, p.visibility) for p in result.pose_landmarks.landmark])
        confidence = np.clip(landmarks[:, 2], 0.0, 1.0)
        # normalised x times the width seen is a pixel-centre coordinate of the image seen
        xy = (landmarks[:, :2] * seen + 0.5) * (full / seen) - 0.5
        xy[confidence == 0] = np.nan
        return xy, confidence

    def close(self) -> None:
        """Release the MediaPipe graph (also done on leaving a ``with`` block)."""
        self._pose.close()

    def __enter__(self) -> BlazePoseDetector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def detect_sequence(sequence: SequenceFolder, detector: str = "mediapipe", scale: float = 1.0,
                    progress: bool = False) -> Keypoints2D:
    """The 2D keypoints of every frame of every camera of a sequence.

    Each camera gets its own detector, which sees that camera's frames in order. The keypoints are
    pixels of the recorded resolution, as ``keypoints2d.npz`` holds them: a sequence opened at a
    ``sequence.toml image_scale`` is detected in its scaled frames and the results are scaled back
    (:attr:`SequenceFolder.keypoints <eetrack.io.sequence.SequenceFolder.keypoints>` scales them
    again on reading).

    Parameters
    ----------
    sequence : SequenceFolder
    detector : str
        One of :data:`DETECTORS`.
    scale : float
        Downscale factor in (0, 1] applied before detection (see :class:`BlazePoseDetector`).
    progress : bool
        Show a progress bar per camera.

    Returns
    -------
    Keypoints2D
        M = 1, layout ``"blazepose_33"``, detector ``"mediapipe"``: ``xy`` of shape
        (T, C, 1, 33, 2), recorded-resolution pixels, NaN (confidence 0) where nobody is detected.

    Raises
    ------
    DetectorUnavailable
        If the detector's package cannot be imported.
    ValueError
        For an unknown detector or a ``scale`` outside (0, 1].
    """
    if detector not in DETECTORS:
        raise ValueError(f"unknown detector {detector!r} (known: {list(DETECTORS)})")
    n_frames, n_cameras = sequence.n_frames, len(sequence.cameras)
    xy = np.full((n_frames, n_cameras, 1, BlazePoseDetector.n_keypoints, 2), np.nan)
    confidence = np.zeros(xy.shape[:-1])
    for c, name in enumerate(sequence.camera_names):
        with BlazePoseDetector(scale) as blazepose:
            for t in tqdm(range(n_frames), disable=not progress, desc=f"detecting ({name})",
                          unit="frame"):
                xy[t, c, 0], confidence[t, c, 0] = blazepose.detect(sequence.image(t, c))
    keypoints = Keypoints2D(xy, confidence, LAYOUT, LAYOUTS[LAYOUT], sequence.camera_names,
                            detector)
    factor = sequence.image_scale
    return keypoints.scaled(1 / factor) if factor != 1.0 else keypoints


def detected_keypoints(sequence: SequenceFolder, progress: bool = True) -> Keypoints2D:
    """Keypoints for a run that must start automatically but whose sequence has none.

    Runs :func:`detect_sequence` (MediaPipe), saves the result as the sequence's
    ``keypoints2d.npz`` (as ``eetrack detect`` would) and returns it at the sequence's
    ``image_scale``, as :attr:`SequenceFolder.keypoints` would.

    Raises
    ------
    ValueError
        With the install hint, when MediaPipe is not installed.
    """
    try:
        keypoints = detect_sequence(sequence, progress=progress)
    except DetectorUnavailable as err:
        raise ValueError(f"{sequence.path} has no ground truth and no 2D keypoints to start "
                         f"from, and {err}; or give --keypoints (OpenPose/Pose2Sim JSON)") from None
    save_keypoints(sequence.path / KEYPOINTS_FILE, keypoints)
    return sequence.at_image_scale(keypoints)
