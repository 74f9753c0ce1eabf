"""2D keypoint detections of a sequence: OpenPose / Pose2Sim JSON folders and ``keypoints2d.npz``.

:class:`Keypoints2D` holds every camera's detections of one sequence in one layout (the keypoint
lists and their mapping to the 15 joints are in :mod:`eetrack.io.keypoint_layouts`, with the known
offsets of detected points from the HumanEva joints). A keypoint is absent exactly where its
confidence is 0; its ``xy`` is then NaN. :func:`to_joints15` maps any layout to the 15 joints.

Files:

- OpenPose JSON (:func:`read_openpose_folder`): one folder per camera, one file per frame,
  ``{"people": [{"pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...]}, ...]}``; Pose2Sim writes the
  same format for every detector it runs (``pose/cam01_json/cam01.0000.json``).
- ``keypoints2d.npz`` (:func:`save_keypoints`, :func:`load_keypoints`): arrays ``xy``
  (T, C, M, K, 2) and ``confidence`` (T, C, M, K), and ``metadata``, a JSON object with
  ``layout``, ``names``, ``camera_names`` and ``detector``; a detection of some frames only
  (``eetrack track --frames``) adds ``detected`` (T,), the frames the detector looked at
  (:func:`detected_frames`).
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.frame_sources import own_frames
from eetrack.io.keypoint_layouts import LAYOUTS, joint_sources
from eetrack.io.npzfile import read_arrays
from eetrack.io.safe_write import atomic_path, read_json
from eetrack.shapes import check_shape

__all__ = [
    "KEYPOINTS_FILE",
    "KeypointError",
    "Keypoints2D",
    "detect_layout",
    "detected_frames",
    "load_keypoints",
    "partial_detection",
    "read_openpose_folder",
    "save_keypoints",
    "to_joints15",
]

#: The file name of a sequence's detections.
KEYPOINTS_FILE = "keypoints2d.npz"
#: Layouts told apart by their keypoint count alone (25 is BODY_25 or BODY_25B).
LAYOUT_BY_COUNT = {17: "coco_17", 26: "halpe_26", 33: "blazepose_33"}
#: Per BODY_25 variant, (neck, left shoulder, right shoulder) keypoint indices.
NECK_TESTS = {"body_25": (1, 5, 2), "body_25b": (17, 5, 6)}
#: Keypoints at or above this confidence take part in the BODY_25 / BODY_25B test.
LAYOUT_MIN_CONFIDENCE = 0.3
_LAYOUT_COUNTS = {len(names) for names in LAYOUTS.values()}
_METADATA_KEYS = ("layout", "names", "camera_names", "detector")


class KeypointError(ValueError):
    """Keypoint detections that cannot be used; the message names the file and the problem."""


# ------------------------------------------------------------------------------ detections
@dataclass(frozen=True, eq=False)
class Keypoints2D:
    """The 2D keypoint detections of one sequence, every camera, every person.

    Parameters
    ----------
    xy : ndarray of shape (T, C, M, K, 2)
        Pixel positions, float64; NaN where a keypoint is absent. M is the most people detected
        in any frame and camera; the others are padded with absent keypoints.
    confidence : ndarray of shape (T, C, M, K)
        Detection confidences in [0, 1], float64; 0 exactly where ``xy`` is NaN.
    layout : str
        A key of :data:`eetrack.io.keypoint_layouts.LAYOUTS`.
    names : tuple of str of length K
        The keypoint names; they must be the layout's.
    camera_names : tuple of str of length C
    detector : str
        What produced the detections (``"openpose"``, ``"mediapipe"``, ...).

    Raises
    ------
    KeypointError
        On shapes, names or confidences that do not fit together.
    """

    xy: np.ndarray
    confidence: np.ndarray
    layout: str
    names: tuple[str, ...]
    camera_names: tuple[str, ...]
    detector: str

    def __post_init__(self):
        xy = np.array(self.xy, dtype=np.float64)
        confidence = np.array(self.confidence, dtype=np.float64)
        check_shape(xy, ("T", "C", "M", "K", 2), "keypoint xy", error=KeypointError)
        if confidence.shape != xy.shape[:-1]:
            raise KeypointError(
                f"keypoint confidence must have shape {xy.shape[:-1]}, got {confidence.shape}")
        self._check_names(xy.shape)
        if not ((confidence >= 0) & (confidence <= 1)).all():
            raise KeypointError("keypoint confidences must lie in [0, 1]")
        if ((confidence > 0) != np.isfinite(xy).all(axis=-1)).any():
            raise KeypointError("keypoint confidence must be 0 exactly where xy is not finite")
        for name, array in (("xy", xy), ("confidence", confidence)):
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "camera_names", tuple(self.camera_names))

    def _check_names(self, shape: tuple[int, ...]) -> None:
        if self.layout not in LAYOUTS:
            raise KeypointError(f"unknown keypoint layout {self.layout!r} (known: {list(LAYOUTS)})")
        if tuple(self.names) != LAYOUTS[self.layout]:
            raise KeypointError(f"keypoint names are not those of layout {self.layout!r}")
        if shape[-2] != len(self.names):
            raise KeypointError(f"{shape[-2]} keypoints in xy but {len(self.names)} names")
        if shape[1] != len(self.camera_names):
            raise KeypointError(f"{shape[1]} cameras in xy but {len(self.camera_names)} names")

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return self.xy.shape[0]

    @property
    def n_cameras(self) -> int:
        """Number of cameras C."""
        return self.xy.shape[1]

    @property
    def n_people(self) -> int:
        """Number of person slots M."""
        return self.xy.shape[2]

    def scaled(self, factor: float) -> Keypoints2D:
        """The detections in images resized by ``factor`` (as :meth:`Camera.scaled`).

        Pixel centres stay consistent: ``x' = (x + 0.5) factor - 0.5``.
        """
        return Keypoints2D((self.xy + 0.5) * factor - 0.5, self.confidence, self.layout,
                           self.names, self.camera_names, self.detector)

    def in_camera_order(self, camera_names) -> Keypoints2D:
        """The detections with their cameras in the order ``camera_names``, if the same cameras.

        For a calibration that lists the cameras in another order; other cameras: unchanged.
        """
        names = tuple(camera_names)
        if sorted(names) != sorted(self.camera_names) or names == self.camera_names:
            return self
        order = [self.camera_names.index(name) for name in names]
        return Keypoints2D(self.xy[:, order], self.confidence[:, order], self.layout,
                           self.names, names, self.detector)

    def shifted(self, offsets) -> Keypoints2D:
        """The detections in the reference camera's time (see :mod:`eetrack.io.frame_sources`).

        Camera c's keypoints at reference frame t are its own at ``t - offsets[c]``, linearly
        interpolated between the two neighbouring frames (position and confidence); a keypoint
        absent in either neighbour, or a time outside the camera's frames, is absent.

        Parameters
        ----------
        offsets : sequence of float of length C
            Frames, camera order.
        """
        offsets = np.asarray(offsets, dtype=np.float64)
        if offsets.shape != (self.n_cameras,):
            raise KeypointError(f"{len(offsets)} time offsets for {self.n_cameras} cameras")
        xy, confidence = np.empty_like(self.xy), np.empty_like(self.confidence)
        times = np.arange(self.n_frames)
        for c, offset in enumerate(offsets):
            lo, hi, w, inside = own_frames(times, offset, self.n_frames)
            wk = w[:, None, None]
            confidence[:, c] = (1 - wk) * self.confidence[lo, c] + wk * self.confidence[hi, c]
            xy[:, c] = (1 - wk[..., None]) * self.xy[lo, c] + wk[..., None] * self.xy[hi, c]
            absent = ~inside[:, None, None] | ~np.isfinite(xy[:, c]).all(axis=-1)
            xy[:, c][absent], confidence[:, c][absent] = np.nan, 0.0
        return Keypoints2D(xy, confidence, self.layout, self.names, self.camera_names,
                           self.detector)

    def most_confident_person(self) -> Keypoints2D:
        """Per frame and camera, the person of the highest mean keypoint confidence.

        Returns
        -------
        Keypoints2D
            With M = 1 (M = 0 stays 0): ``xy`` of shape (T, C, 1, K, 2).
        """
        if self.n_people == 0:
            return self
        best = self.confidence.mean(axis=-1).argmax(axis=-1)[:, :, None, None]  # (T, C, 1, 1)
        return Keypoints2D(np.take_along_axis(self.xy, best[..., None], axis=2),
                           np.take_along_axis(self.confidence, best, axis=2),
                           self.layout, self.names, self.camera_names, self.detector)


def to_joints15(keypoints: Keypoints2D) -> tuple[np.ndarray, np.ndarray]:
    """The 15 joints of docs/conventions.md from detections of any layout.

    Each joint is one keypoint or the mean of several (see :mod:`eetrack.io.keypoint_layouts`);
    the known offsets of detected points from the HumanEva joints are left uncorrected.

    Parameters
    ----------
    keypoints : Keypoints2D

    Returns
    -------
    xy : ndarray of shape (T, C, M, 15, 2)
        Pixels; NaN where a joint is missing or one of its keypoints is absent.
    confidence : ndarray of shape (T, C, M, 15)
        The minimum of the joint's keypoint confidences; 0 where ``xy`` is NaN (always for the
        head of a layout without a head top).
    """
    lead = keypoints.confidence.shape[:-1]
    xy = np.full((*lead, len(JOINT_NAMES), 2), np.nan)
    confidence = np.zeros((*lead, len(JOINT_NAMES)))
    for j, parts in enumerate(joint_sources(keypoints.layout)):
        if parts:
            xy[..., j, :] = keypoints.xy[..., parts, :].mean(axis=-2)
            confidence[..., j] = keypoints.confidence[..., parts].min(axis=-1)
    return xy, confidence


def detect_layout(xy: np.ndarray, confidence: np.ndarray, source="keypoints") -> str:
    """The layout of detections, from their keypoint count and, for 25, their geometry.

    17, 26 and 33 keypoints are COCO, HALPE and BlazePose. 25 are BODY_25 or BODY_25B, told apart
    by where the neck lies: BODY_25's keypoint 1 (Neck) near the midpoint of 2 and 5 (the
    shoulders), BODY_25B's 17 (Neck) near the midpoint of 5 and 6. For each hypothesis the
    distance of its neck from its shoulders' midpoint, over the shoulder width, is taken at every
    detection with the three keypoints at confidence >= :data:`LAYOUT_MIN_CONFIDENCE`; the
    hypothesis of the smaller median wins.

    Parameters
    ----------
    xy : ndarray of shape (..., K, 2)
    confidence : ndarray of shape (..., K)
    source : str or Path
        What the detections come from, for the messages.

    Returns
    -------
    str
        A key of :data:`eetrack.io.keypoint_layouts.LAYOUTS`.

    Raises
    ------
    KeypointError
        For a count of no layout, or 25 keypoints without a confident neck and shoulders under
        both hypotheses.
    """
    count = xy.shape[-2]
    if count in LAYOUT_BY_COUNT:
        return LAYOUT_BY_COUNT[count]
    if count != 25:
        raise _unknown_count(source, count)
    offsets = {name: _neck_offset(xy, confidence, *tip) for name, tip in NECK_TESTS.items()}
    if np.isnan(list(offsets.values())).any():
        raise KeypointError(f"{source}: too few confident necks and shoulders to tell BODY_25 "
                            "from BODY_25B; pass layout='body_25' or 'body_25b'")
    return min(offsets, key=offsets.get)


def _unknown_count(source, count: int) -> KeypointError:
    return KeypointError(f"{source}: {count} keypoints per person fit no layout "
                         f"(known counts: {sorted(_LAYOUT_COUNTS)})")


def _neck_offset(xy: np.ndarray, confidence: np.ndarray, neck: int, left: int,
                 right: int) -> float:
    """Median distance of ``neck`` from the midpoint of ``left`` and ``right``, in their spans."""
    confident = (confidence[..., [neck, left, right]] >= LAYOUT_MIN_CONFIDENCE).all(axis=-1)
    n, a, b = (xy[..., i, :][confident] for i in (neck, left, right))  # (N, 2) each
    if not len(n):
        return np.nan
    width = np.maximum(np.linalg.norm(a - b, axis=-1), 1.0)
    return float(np.median(np.linalg.norm(n - (a + b) / 2, axis=-1) / width))


# ----------------------------------------------------------------------------------- npz file
def save_keypoints(path, keypoints: Keypoints2D, detected=None) -> Path:
    """Write ``keypoints2d.npz`` atomically (a temporary file in the same folder, then a rename).

    Parameters
    ----------
    path : str or Path
        The file to write (conventionally :data:`KEYPOINTS_FILE`).
    keypoints : Keypoints2D
    detected : array_like of shape (T,), bool, optional
        The frames a detector looked at, for a detection of some frames only; None: every frame
        (:func:`detected_frames`).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    metadata = {key: getattr(keypoints, key) for key in _METADATA_KEYS}
    covered = {} if detected is None else {"detected": np.asarray(detected, dtype=bool)}
    with atomic_path(path) as temporary, open(temporary, "wb") as f:
        np.savez(f, xy=keypoints.xy, confidence=keypoints.confidence,
                 metadata=np.array(json.dumps(metadata)), **covered)
    return path


def detected_frames(path) -> np.ndarray:
    """The frames (T,) bool of a file of :func:`save_keypoints` that its detector looked at.

    All for a file without ``detected`` (every frame, an import). Raises :class:`KeypointError`
    as :func:`load_keypoints` does, and for a ``detected`` not of ``xy``'s length.
    """
    n_frames = load_keypoints(path).n_frames  # refused as a run would refuse it
    detected = read_arrays(path, KeypointError).get("detected", np.ones(n_frames, dtype=bool))
    if detected.shape != (n_frames,) or detected.dtype != bool:
        raise KeypointError(f"{path}: 'detected' must be {n_frames} booleans, got "
                            f"{detected.dtype} of shape {detected.shape}")
    return detected


def partial_detection(path) -> bool:
    """Whether ``path`` is a readable file of :func:`save_keypoints` of some frames only."""
    try:
        return not detected_frames(path).all()
    except KeypointError:  # unreadable: refused where it is read
        return False


def load_keypoints(path) -> Keypoints2D:
    """Read a file of :func:`save_keypoints`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Keypoints2D

    Raises
    ------
    KeypointError
        Naming the file, when it is missing, not a readable (or a truncated) ``.npz``, lacks an
        array or metadata, or holds detections that do not fit together.
    """
    path = Path(path)
    if not path.is_file():
        raise KeypointError(f"{path}: no such keypoint file")
    arrays = read_arrays(path, KeypointError)
    missing = [k for k in ("xy", "confidence", "metadata") if k not in arrays]
    if missing:
        raise KeypointError(f"{path}: missing array(s) {missing} (found {sorted(arrays)})")
    metadata = read_json(path, KeypointError, str(arrays["metadata"]), "malformed metadata")
    try:
        fields = {key: metadata[key] for key in _METADATA_KEYS}
    except (KeyError, TypeError) as err:
        raise KeypointError(f"{path}: malformed metadata: {err!r}") from None
    try:
        return Keypoints2D(arrays["xy"], arrays["confidence"], **fields)
    except (KeypointError, TypeError) as err:
        raise KeypointError(f"{path}: {err}") from None


# ------------------------------------------------------------------------------ OpenPose JSON
def read_openpose_folder(root, camera_names: Sequence[str], layout: str = "auto",
                         n_frames: int | None = None, *,
                         detector: str = "openpose") -> Keypoints2D:
    """Read OpenPose / Pose2Sim JSON keypoint files, one sub-folder of ``root`` per camera.

    Camera folders. Each camera's folder is the sub-folder named exactly like the camera, else
    the one named ``<camera>_json`` (Pose2Sim's ``pose/cam01_json/``). When no camera has a folder
    of its name and ``root`` has as many sub-folders as there are cameras, the sub-folders sorted
    by name are the cameras in the order of ``camera_names`` (the calibration's order: Pose2Sim
    pairs them the same way). Any other case is an error.

    Frames. The ``.json`` files of a folder are ordered by the frame number in their names, the
    last run of digits (``cam01.0012.json``, ``cam01_000000000012_keypoints.json``); a file's frame
    index is its rank in that order, so the first file is frame 0. Every camera must have the same
    number of files or, with ``n_frames``, at least ``n_frames`` (the first ``n_frames`` are read).

    Detections. A file's ``people`` are its detections (an empty list: nobody in that frame);
    a keypoint of confidence 0 is absent (``xy`` NaN). Confidences are clipped to [0, 1].

    Parameters
    ----------
    root : str or Path
        The folder holding the camera folders.
    camera_names : sequence of str
        The C cameras, in calibration order.
    layout : str
        A key of :data:`eetrack.io.keypoint_layouts.LAYOUTS`, or ``"auto"`` to decide from the
        keypoint count and geometry (:func:`detect_layout`).
    n_frames : int, optional
        The number of frames T to read.
    detector : str
        Recorded in the result.

    Returns
    -------
    Keypoints2D
        M is the most people in any file.

    Raises
    ------
    KeypointError
        Naming the folder or file: a missing camera folder, too few files, an unreadable or
        malformed JSON file, a keypoint count of no layout (or not the given layout's).
    """
    root = Path(root)
    camera_names = tuple(camera_names)
    if layout != "auto" and layout not in LAYOUTS:
        raise KeypointError(f"unknown keypoint layout {layout!r} (known: {list(LAYOUTS)})")
    folders = _camera_folders(root, camera_names)
    files = _frames_of_every_camera(root, folders, n_frames)
    people = [[_read_people(path) for path in camera] for camera in files]  # C x T
    if layout == "auto":
        count = _keypoint_count(files, people, None, "")
        if count is None:
            raise KeypointError(f"{root}: nobody detected in any file, so no layout to detect; "
                                "pass layout=")
    else:
        count = len(LAYOUTS[layout])
        _keypoint_count(files, people, count, f"layout {layout!r}")
    xy, confidence = _stack(people, count)
    if layout == "auto":
        layout = detect_layout(xy, confidence, source=root)
    return Keypoints2D(xy, confidence, layout, LAYOUTS[layout], camera_names, detector)


def _camera_folders(root: Path, camera_names: tuple[str, ...]) -> list[Path]:
    """The folder of each camera, in ``camera_names`` order (see :func:`read_openpose_folder`)."""
    if not root.is_dir():
        raise KeypointError(f"{root}: no such keypoint folder")
    if not camera_names or len(set(camera_names)) != len(camera_names):
        raise KeypointError(f"{root}: camera names must be distinct and at least one, "
                            f"got {list(camera_names)}")
    subfolders = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    by_name = {p.name: p for p in subfolders}
    found = [by_name.get(c, by_name.get(f"{c}_json")) for c in camera_names]
    if all(found):
        return found
    if any(found):
        missing = [c for c, f in zip(camera_names, found, strict=True) if f is None]
        raise KeypointError(f"{root}: no folder <camera> or <camera>_json for cameras {missing}")
    if len(subfolders) == len(camera_names):
        return subfolders
    raise KeypointError(
        f"{root}: no folder named after the cameras {list(camera_names)}, and "
        f"{len(subfolders)} sub-folders for {len(camera_names)} cameras")


def _frame_files(folder: Path) -> dict[int, Path]:
    """The ``.json`` files of ``folder`` by the last number in their names (distinct)."""
    numbered: dict[int, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.is_file() and path.suffix.lower() == ".json":
            digits = re.findall(r"\d+", path.stem)
            if not digits:
                raise KeypointError(f"{path}: no frame number in the file name")
            n = int(digits[-1])
            if n in numbered:
                first, second = sorted([numbered[n], path])
                raise KeypointError(f"{second}: frame number {n} also in {first.name}")
            numbered[n] = path
    return dict(sorted(numbered.items()))


def _frames_of_every_camera(root: Path, folders: list[Path],
                            n_frames: int | None) -> list[list[Path | None]]:
    """Per camera, the file of each of the T frames, aligned by frame number (None: no file).

    The frames are the frame numbers of all cameras together, in order, as many as the camera
    with the most files has (or ``n_frames``). A number one camera lacks is a frame without
    detection there (one warning naming the camera's folder and the numbers), so that no camera
    goes out of step with the others; a camera whose files stop before the last frame is
    refused; files after the last frame are left out (with a warning, unless ``n_frames`` asked
    for fewer). Example: a camera without ``0050.json`` but with ``0100.json``, the others
    ``0000`` to ``0099``: 100 frames, that camera's frame 50 without detection, its frame 100
    left out.
    """
    if n_frames is not None and n_frames < 1:
        raise KeypointError(f"{root}: n_frames must be at least 1, got {n_frames}")
    numbered = [_frame_files(folder) for folder in folders]
    most = max(len(files) for files in numbered)
    grid = sorted(set().union(*numbered))[:most if n_frames is None else n_frames]
    if not grid:
        raise KeypointError(f"{root}: no .json keypoint files in the camera folders")
    expected = len(grid) if n_frames is None else n_frames
    why = ("n_frames" if n_frames is not None else
           f"as in {folders[[len(f) for f in numbered].index(most)]}" if most == expected else
           "the frame numbers of all cameras")
    aligned = []
    for folder, files in zip(folders, numbered, strict=True):
        if len(grid) < expected or not files or max(files) < grid[-1]:
            last = f"; the last is frame number {max(files)}" if files and most != expected else ""
            raise KeypointError(f"{folder}: {len(files)} .json files, expected {expected} ({why})"
                                f"{last}")
        missing = [n for n in grid if n not in files]
        if missing:
            warnings.warn(f"{folder}: no keypoint file for frame number"
                          f"{'s' * (len(missing) > 1)} {_numbers(missing)}; "
                          f"{'those frames have' if len(missing) > 1 else 'that frame has'} no "
                          "detection in this camera (aligned by frame number)", stacklevel=4)
        beyond = [n for n in files if n > grid[-1]]
        if beyond and n_frames is None:
            warnings.warn(f"{folder}: keypoint files after frame number {grid[-1]} left out "
                          f"(frame number{'s' * (len(beyond) > 1)} {_numbers(beyond)}: no "
                          f"camera has more than {most} files)", stacklevel=4)
        aligned.append([files.get(n) for n in grid])
    return aligned


def _numbers(values: list[int]) -> str:
    """A few frame numbers, for a message."""
    return ", ".join(map(str, values[:5])) + (f" ... ({len(values)} in all)"
                                               if len(values) > 5 else "")


def _read_people(path: Path | None) -> list[np.ndarray]:
    """The people of one OpenPose JSON file, each an array of shape (K, 3) of x, y, confidence.

    ``path`` None (no file for the frame): nobody.
    """
    if path is None:
        return []
    data = read_json(path, KeypointError)
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise KeypointError(f"{path}: no 'people' list (not an OpenPose keypoint file)")
    found = []
    for person in people:
        values = person.get("pose_keypoints_2d", []) if isinstance(person, dict) else None
        try:
            values = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            values = None
        if values is None or values.ndim != 1 or len(values) % 3:
            raise KeypointError(f"{path}: 'pose_keypoints_2d' is not a list of x, y, confidence "
                                "triplets")
        if len(values):
            found.append(values.reshape(-1, 3))
    return found


def _keypoint_count(files: list[list[Path]], people: list[list[list[np.ndarray]]],
                    expected: int | None, why: str) -> int | None:
    """The one keypoint count K of every detection (None: nobody detected).

    ``expected`` (explained by ``why``) is the count required; None takes the first file's, which
    must be a layout's.
    """
    for camera_files, camera_people in zip(files, people, strict=True):
        for path, persons in zip(camera_files, camera_people, strict=True):
            for person in persons:
                if expected is None:
                    expected, why = len(person), f"as in {path}"
                    if expected not in _LAYOUT_COUNTS:
                        raise _unknown_count(path, expected)
                elif len(person) != expected:
                    raise KeypointError(f"{path}: {len(person)} keypoints per person, expected "
                                        f"{expected} ({why})")
    return expected


def _stack(people: list[list[list[np.ndarray]]], count: int) -> tuple[np.ndarray, np.ndarray]:
    """``xy`` (T, C, M, K, 2) and ``confidence`` (T, C, M, K) from per-camera, per-frame people."""
    n_people = max(len(persons) for camera in people for persons in camera)
    values = np.full((len(people[0]), len(people), n_people, count, 3), np.nan)
    for c, camera in enumerate(people):
        for t, persons in enumerate(camera):
            if persons:
                values[t, c, : len(persons)] = np.stack(persons)
    confidence = np.nan_to_num(np.clip(values[..., 2], 0.0, 1.0), nan=0.0)
    absent = (confidence == 0) | ~np.isfinite(values[..., :2]).all(axis=-1)
    confidence[absent] = 0.0
    xy = np.where(absent[..., None], np.nan, values[..., :2])
    return xy, confidence
