"""The sequence folder: calibrated multi-view frames and optional ground truth.

Layout (docs/conventions.md)::

    calibration.toml   anipose / Pose2Sim cameras (see eetrack.io.calibration)
    images/<camera name>/000000.png ...   or   videos/<camera name>.<mp4|avi|mov|mkv>
    sequence.toml      optional: fps, up_axis = "z", units = "m", [body] measurements
    groundtruth.npz    optional: joints (T, 15, 3), valid (T,) bool, joint_names (15,)
    keypoints2d.npz    optional: 2D keypoints (eetrack.io.keypoints; eetrack detect)
    masks.npz          optional: the detector's person masks (eetrack.io.person_masks)

When both ``images/`` and ``videos/`` exist the images are used. Image files of a camera are
ordered by the numbers in their names. :meth:`SequenceFolder.open` checks everything it can without
decoding every frame: the calibration, one folder or video per camera and no extra ones, equal
frame counts, image files numbered without gaps or duplicates, the first frame of every camera
(readable, of the calibrated size), the ground truth and the plausibility of it all
(:mod:`eetrack.io.plausibility`: a person of human size in the joint order of docs/conventions.md,
seen by the cameras); a frame that later turns out unreadable raises :class:`SequenceError` naming
its file.

Units and axes. ``units`` (m, cm or mm) applies to the calibration translations and the ground
truth joints; ``up_axis = "y"`` marks a Y-up world. Both are converted when the sequence is opened
so that everything inside eetrack is in metres with Z up:

    X_world = s A X_file,   A = [[1, 0, 0], [0, 0, -1], [0, 1, 0]] (Y up) or I (Z up),

i.e. ``(x, y, z)_zup = (x, -z, y)_yup``, a rotation by +90 degrees about x (OpenSim's
x forward, y up, z right becomes x forward, z up, y left), and ``s`` the unit in metres. A camera
``x_cam = R X_file + t`` (file units) becomes ``R' = R A^T``, ``t' = s t`` (metres).
:attr:`SequenceFolder.world_from_file` holds ``s A`` as a 4x4 matrix;
:meth:`SequenceFolder.file_from_world` maps results back to the file's frame.
"""

from __future__ import annotations

import re
import shlex
import tomllib
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from eetrack.geometry.body import JOINT_NAMES, BodyShape
from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import (
    CalibrationError,
    read_calibration_toml,
    write_calibration_toml,
)
from eetrack.io.frame_sources import (
    IMAGE_SUFFIXES,
    Resized,
    SequenceError,
    Shifted,
    checked_offsets,
    common_frames,
    frame_sources,
)
from eetrack.io.keypoints import KEYPOINTS_FILE, KeypointError, Keypoints2D, load_keypoints
from eetrack.io.npzfile import read_arrays
from eetrack.io.owned_folder import replacing_folder
from eetrack.io.person_masks import MASKS_FILE, MaskError, PersonMasks, load_masks
from eetrack.io.plausibility import UNITS_M, check_body, check_groundtruth
from eetrack.io.safe_write import atomic_path
from eetrack.io.tomlfile import format_toml
from eetrack.shapes import check_shape

__all__ = ["GroundTruth", "SequenceError", "SequenceFolder", "body_shape_for",
           "sequence_frame_rate", "write_sequence"]

#: rotation taking a Y-up file world to eetrack's Z-up world, (x, y, z)_zup = (x, -z, y)_yup
ZUP_FROM_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
SEQUENCE_KEYS = ("fps", "up_axis", "units", "body", "image_scale")


# ------------------------------------------------------------------------------- ground truth
@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Reference 3D joints of a sequence.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        Joint positions, metres, in ``joint_names`` order.
    valid : ndarray of shape (T,) of bool, optional
        Frames with usable ground truth (default: all). A frame with a non-finite joint is
        made invalid.
    joint_names : tuple of str
        The 15 names of :data:`eetrack.geometry.body.JOINT_NAMES` in any order; the joints are
        reordered to that order, so ``joint_names`` always equals ``JOINT_NAMES`` after
        construction.
    """

    joints: np.ndarray
    valid: np.ndarray | None = None
    joint_names: tuple[str, ...] = field(default=JOINT_NAMES)

    def __post_init__(self):
        joints = np.array(self.joints, dtype=np.float64)
        check_shape(joints, ("T", len(JOINT_NAMES), 3), "ground truth joints")
        T = joints.shape[0]
        valid = np.ones(T, bool) if self.valid is None else np.asarray(self.valid)
        check_shape(valid, (T,), "ground truth valid")
        if valid.dtype != bool and not np.isin(valid, (0, 1)).all():
            raise ValueError("ground truth valid must be booleans (or 0/1)")
        names = tuple(str(n) for n in self.joint_names)
        unknown = sorted(set(names) - set(JOINT_NAMES))
        if unknown or len(names) != len(JOINT_NAMES) or len(set(names)) != len(names):
            raise ValueError(
                f"ground truth joint_names must be the 15 joints {list(JOINT_NAMES)} "
                f"(any order); got {list(names)}" + (f", unknown {unknown}" if unknown else ""))
        joints = joints[:, [names.index(n) for n in JOINT_NAMES]]
        valid = valid.astype(bool) & np.isfinite(joints).all(axis=(1, 2))
        joints.setflags(write=False)
        valid.setflags(write=False)
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "valid", valid)
        object.__setattr__(self, "joint_names", JOINT_NAMES)

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return self.joints.shape[0]

    @classmethod
    def load(cls, path) -> GroundTruth:
        """Read ``groundtruth.npz`` (joints; valid and joint_names optional)."""
        path = Path(path)
        arrays = read_arrays(path, SequenceError)
        if "joints" not in arrays:
            raise SequenceError(f"{path}: missing array 'joints' (found {sorted(arrays)})")
        try:
            return cls(arrays["joints"], arrays.get("valid"),
                       tuple(arrays.get("joint_names", JOINT_NAMES)))
        except ValueError as err:
            raise SequenceError(f"{path}: {err}") from None

    def save(self, path) -> None:
        """Write ``groundtruth.npz`` with joints, valid and joint_names."""
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, joints=self.joints, valid=self.valid, joint_names=np.array(JOINT_NAMES))


# ----------------------------------------------------------------------------------- settings
def sequence_frame_rate(folder) -> float:
    """The frame rate of a sequence folder, from its ``sequence.toml`` alone (nothing decoded).

    Raises
    ------
    SequenceError
        If ``folder`` has no ``calibration.toml`` (it is not a sequence folder) or its
        ``sequence.toml`` is invalid.
    """
    folder = Path(folder)
    if not (folder / "calibration.toml").is_file():
        raise SequenceError(f"{folder}: not a sequence folder (no calibration.toml)")
    return _read_settings(folder / "sequence.toml")["fps"]


def _read_settings(path: Path) -> dict:
    """``sequence.toml`` with defaults; unknown keys give a warning."""
    settings = {"fps": 60.0, "up_axis": "z", "units": "m", "body": {}, "image_scale": 1.0}
    if not path.exists():
        return settings
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SequenceError(f"{path}: not a valid TOML file: {err}") from None
    unknown = sorted(set(data) - set(SEQUENCE_KEYS))
    if unknown:
        warnings.warn(f"{path}: unknown keys {unknown} ignored (known: {list(SEQUENCE_KEYS)})",
                      stacklevel=3)
    settings.update({k: data[k] for k in SEQUENCE_KEYS if k in data})
    fps = settings["fps"]
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps < np.inf:
        raise SequenceError(f"{path}: fps must be a positive number, got {fps!r}")
    settings["fps"] = float(fps)
    if settings["up_axis"] not in ("z", "y"):
        raise SequenceError(f"{path}: up_axis must be \"z\" or \"y\", got {settings['up_axis']!r}")
    if settings["units"] not in UNITS_M:
        raise SequenceError(
            f"{path}: units must be one of {list(UNITS_M)}, got {settings['units']!r}")
    if not isinstance(settings["body"], dict):
        raise SequenceError(f"{path}: body must be a table ([body]), got {settings['body']!r}")
    check_body(settings["body"], path)
    s = settings["image_scale"]
    if isinstance(s, bool) or not isinstance(s, int | float) or not 0 < s <= 1:
        raise SequenceError(f"{path}: image_scale must be a number in (0, 1], got {s!r}")
    settings["image_scale"] = float(s)
    return settings


# ----------------------------------------------------------------------------------- sequence
class SequenceFolder:
    """A calibrated multi-view sequence folder, opened with :meth:`SequenceFolder.open`.

    Attributes
    ----------
    path : Path
    cameras : list of Camera
        Metres, Z-up world (converted from the file's units and axes).
    groundtruth : GroundTruth or None
        Metres, Z-up world.
    fps : float
        Frame rate (60 when sequence.toml does not say).
    body : dict
        The ``[body]`` table of sequence.toml, or ``{}``.
    image_scale : float
        ``sequence.toml image_scale``: frames, cameras and keypoints are scaled by it (1: the
        recorded resolution).
    time_offsets : dict or None
        Per camera name its time offset, frames, when opened with offsets (:meth:`open`).
    """

    def __init__(self, path: Path, cameras: list[Camera], sources: list, fps: float,
                 groundtruth: GroundTruth | None, body: dict, world_from_file: np.ndarray,
                 image_scale: float = 1.0, time_offsets: dict | None = None):
        self.path = path
        self.image_scale = image_scale
        self.time_offsets = time_offsets
        self.cameras = cameras
        self._sources = sources
        self.fps = fps
        self.groundtruth = groundtruth
        self.body = body
        self._world_from_file = world_from_file
        self._person_masks: PersonMasks | None = None

    @classmethod
    def open(cls, path, offsets: dict | None = None) -> SequenceFolder:
        """Open and validate a sequence folder.

        Parameters
        ----------
        path : str or Path
        offsets : dict, optional
            Every camera's time offset by name, frames: its frames, keypoints and masks are
            then its own at ``t - offsets[c]`` (:class:`~eetrack.io.frame_sources.Shifted`).

        Returns
        -------
        SequenceFolder

        Raises
        ------
        SequenceError
            With one message naming the file and the problem (see the module docstring).
        """
        path = Path(path)
        if not path.is_dir():
            raise SequenceError(f"{path}: not a sequence folder (no such directory)")
        settings = _read_settings(path / "sequence.toml")
        scale = UNITS_M[settings["units"]]
        A = ZUP_FROM_YUP if settings["up_axis"] == "y" else np.eye(3)
        calibration = path / "calibration.toml"
        if not calibration.is_file():
            if (path / "calibration").is_dir() and (path / "videos").is_dir():
                raise SequenceError(f"{path}: a Pose2Sim project, not a sequence folder: run "
                                    f"`eetrack import pose2sim {shlex.quote(str(path))} --out SEQ"
                                    "` first (--image-scale 0.5 for 1080p video), then track SEQ")
            raise SequenceError(f"{path}: missing calibration.toml")
        try:
            cameras = [Camera(c.name, c.size, c.K, c.dist, c.R @ A.T, scale * c.t)
                       for c in read_calibration_toml(calibration)]
        except CalibrationError as err:
            raise SequenceError(str(err)) from None
        sources = frame_sources(path, cameras)
        factor = settings["image_scale"]
        if factor != 1.0:  # track at a lower resolution: cameras and frames scaled alike
            cameras = [c.scaled(factor) for c in cameras]
            sources = [Resized(s, c) for s, c in zip(sources, cameras, strict=True)]
        counts = {cam.name: s.n_frames for cam, s in zip(cameras, sources, strict=True)}
        if len(set(counts.values())) > 1:
            listing = ", ".join(f"{name} {n}" for name, n in counts.items())
            raise SequenceError(f"{path}: frame counts differ between cameras: {listing} (cut "
                                "them to the same count; eetrack sync measures time offsets)")
        groundtruth = None
        gt_path = path / "groundtruth.npz"
        if gt_path.exists():
            gt = GroundTruth.load(gt_path)
            n_frames = sources[0].n_frames
            if gt.n_frames != n_frames:
                raise SequenceError(f"{gt_path}: {gt.n_frames} frames of ground truth but "
                                    f"{n_frames} frames of images")
            groundtruth = GroundTruth(scale * gt.joints @ A.T, gt.valid)
            check_groundtruth(groundtruth, cameras, path, settings["units"], settings["body"])
        world_from_file = np.eye(4)
        world_from_file[:3, :3] = scale * A
        if offsets is not None:
            offsets = checked_offsets(offsets, [c.name for c in cameras], path)
            sources = [Shifted(s, offsets[c.name]) for s, c in zip(sources, cameras, strict=True)]
        return cls(path, cameras, sources, settings["fps"], groundtruth, settings["body"],
                   world_from_file, factor, offsets)

    # ------------------------------------------------------------------------------ properties
    @property
    def camera_names(self) -> list[str]:
        """The cameras' names, in calibration order."""
        return [c.name for c in self.cameras]

    @property
    def n_frames(self) -> int:
        """Number of frames T (every camera has them all)."""
        return self._sources[0].n_frames

    @property
    def covered_frames(self) -> range:
        """The frames where every camera has its own (:func:`.frame_sources.common_frames`)."""
        return common_frames(self._offsets if self.time_offsets else [], self.n_frames)

    def in_reference_time(self, keypoints: Keypoints2D) -> Keypoints2D:
        """Keypoints of the cameras' own frames in the reference camera's (with offsets)."""
        return keypoints.shifted(self._offsets) if self.time_offsets else keypoints

    _offsets = property(lambda self: [self.time_offsets[n] for n in self.camera_names])

    @property
    def keypoints(self) -> Keypoints2D | None:
        """The 2D keypoints of ``keypoints2d.npz`` (``eetrack detect`` or an import), if any.

        Raises
        ------
        KeypointError
            If the file is unreadable or is not of this sequence's cameras and frames.
        """
        path = self.path / KEYPOINTS_FILE
        if not path.exists():
            return None
        return self.fitting_keypoints(load_keypoints(path), path)

    def fitting_keypoints(self, keypoints: Keypoints2D, source) -> Keypoints2D:
        """``keypoints`` read from ``source``, checked against this sequence, at its image scale.

        Raises :class:`KeypointError` naming ``source`` for other cameras or frame counts.
        """
        kp = keypoints.in_camera_order(self.camera_names)  # the same cameras, in any order
        self._check_fit(source, "keypoints", kp.camera_names, kp.n_frames, KeypointError)
        return self.in_reference_time(self.at_image_scale(kp))

    def _check_fit(self, source, what: str, camera_names, n_frames: int,
                   error: type[Exception]) -> None:
        """Raise ``error`` naming ``source`` unless its cameras and frame count are this one's."""
        if list(camera_names) != self.camera_names:
            raise error(f"{source}: {what} of cameras {list(camera_names)}, but the calibration "
                        f"has {self.camera_names}")
        if n_frames != self.n_frames:
            raise error(f"{source}: {what} of {n_frames} frames, but the sequence has "
                        f"{self.n_frames}")

    @property
    def person_masks(self) -> PersonMasks | None:
        """The detector's person masks of ``masks.npz`` (``eetrack detect``), if any.

        Raises :class:`MaskError` if unreadable or not of this sequence (:meth:`checked_masks`).
        """
        if self._person_masks is not None:
            return self._person_masks
        path = self.path / MASKS_FILE
        if not path.exists():
            return None
        masks = self.checked_masks(load_masks(path), path)
        return masks.shifted(self._offsets) if self.time_offsets else masks

    def checked_masks(self, masks: PersonMasks, source) -> PersonMasks:
        """``masks`` read from ``source`` (cameras' own time), checked against this sequence.

        Raises :class:`MaskError` naming ``source`` for other cameras, frames or image sizes.
        """
        self._check_fit(source, "masks", masks.camera_names, masks.n_frames, MaskError)
        for name, size, cam in zip(self.camera_names, masks.image_sizes, self.cameras,
                                   strict=True):
            recorded = tuple(round(v / self.image_scale) for v in cam.size)
            if tuple(size) != recorded:
                raise MaskError(f"{source}: camera {name!r}'s masks are of {size[0]}x{size[1]} "
                                f"images, but its images are {recorded[0]}x{recorded[1]}")
        return masks

    def use_person_masks(self, masks: PersonMasks) -> None:
        """Masks of the cameras' own frames for this open folder only (detections not saved)."""
        self._person_masks = masks.shifted(self._offsets) if self.time_offsets else masks

    def at_image_scale(self, keypoints: Keypoints2D) -> Keypoints2D:
        """Keypoints in recorded-resolution pixels, moved to this sequence's ``image_scale``."""
        return keypoints.scaled(self.image_scale) if self.image_scale != 1.0 else keypoints

    @property
    def image_size(self) -> tuple[int, int]:
        """The ``(width, height)`` shared by all cameras."""
        sizes = {c.size for c in self.cameras}
        if len(sizes) > 1:
            raise SequenceError(f"{self.path}: cameras have different image sizes "
                                f"{[c.size for c in self.cameras]}: use cameras[c].size")
        return self.cameras[0].size

    @property
    def world_from_file(self) -> np.ndarray:
        """Ndarray of shape (4, 4): eetrack world (metres, Z up) from the file's frame."""
        return self._world_from_file.copy()

    def file_from_world(self, points: np.ndarray) -> np.ndarray:
        """Map world points (metres, Z up) back to the file's units and axes.

        Parameters
        ----------
        points : ndarray of shape (..., 3)

        Returns
        -------
        ndarray of shape (..., 3)
        """
        return np.asarray(points) @ np.linalg.inv(self._world_from_file[:3, :3]).T

    # ---------------------------------------------------------------------------------- frames
    def _camera_index(self, camera: int | str) -> int:
        if isinstance(camera, str):
            if camera not in self.camera_names:
                raise KeyError(f"{self.path}: no camera {camera!r} (cameras: {self.camera_names})")
            return self.camera_names.index(camera)
        if not 0 <= camera < len(self.cameras):
            raise IndexError(f"{self.path}: camera index {camera} out of range "
                             f"0..{len(self.cameras) - 1}")
        return camera

    def image(self, t: int, camera: int | str) -> np.ndarray:
        """One frame of one camera.

        Parameters
        ----------
        t : int
            Frame index, ``0 <= t < n_frames``.
        camera : int or str
            Camera index or name.

        Returns
        -------
        ndarray of shape (H, W, 3), uint8, BGR
        """
        if not 0 <= t < self.n_frames:
            raise IndexError(f"{self.path}: frame {t} out of range 0..{self.n_frames - 1}")
        return self._sources[self._camera_index(camera)].read(t)

    def sample(self, frames, camera: int | str) -> list[np.ndarray]:
        """Several frames of one camera, read in one pass (no seeking in videos).

        Parameters
        ----------
        frames : sequence of int
            Increasing frame indices.
        camera : int or str

        Returns
        -------
        list of ndarray of shape (H, W, 3), uint8, BGR
        """
        frames = [int(t) for t in frames]
        if frames and not 0 <= min(frames) <= max(frames) < self.n_frames:
            raise IndexError(f"{self.path}: frames {frames} out of range 0..{self.n_frames - 1}")
        return self._sources[self._camera_index(camera)].sample(frames)

    def frames(self, start: int = 0, stop: int | None = None
               ) -> Iterator[tuple[int, list[np.ndarray]]]:
        """Iterate over frames ``start <= t < stop``, reading videos sequentially.

        Yields
        ------
        t : int
        images : list of ndarray of shape (H, W, 3), uint8, BGR
            One image per camera, in camera order.
        """
        stop = self.n_frames if stop is None else stop
        if not 0 <= start <= stop <= self.n_frames:
            raise IndexError(f"{self.path}: frames [{start}, {stop}) out of range "
                             f"0..{self.n_frames}")
        streams = [s.iterate(start, stop) for s in self._sources]
        yield from enumerate((list(views) for views in zip(*streams, strict=True)), start=start)

    def close(self) -> None:
        """Release open video files (also done on leaving a ``with`` block)."""
        for source in self._sources:
            source.close()

    def __enter__(self) -> SequenceFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"SequenceFolder({str(self.path)!r}, cameras={self.camera_names}, "
                f"n_frames={self.n_frames}, fps={self.fps}, "
                f"groundtruth={self.groundtruth is not None})")


# ------------------------------------------------------------------------------------- writer
def write_sequence(path, cameras: list[Camera], frames: Iterable[list[np.ndarray]],
                   groundtruth: GroundTruth | None = None, fps: float = 60.0,
                   body: dict | None = None, image_format: str = "png") -> Path:
    """Write a sequence folder (images, calibration.toml, sequence.toml, groundtruth.npz).

    Frames are written as they come: ``frames`` may be a generator. The folder is written under
    a temporary name beside ``path`` and renamed to it when complete (with its ground truth), so
    an interrupted or failed write leaves no sequence that looks complete
    (:func:`eetrack.io.owned_folder.replacing_folder`; ``path`` must be new or empty).

    Parameters
    ----------
    path : str or Path
        A folder that does not exist yet or is empty.
    cameras : list of Camera
        Metres, Z-up world; their names become the image folder names.
    frames : iterable of list of ndarray of shape (H, W, 3), uint8, BGR
        Over time; per frame one image per camera, in camera order, of the calibrated size.
    groundtruth : GroundTruth, optional
        With as many frames as ``frames``.
    fps : float
    body : dict, optional
        Written as the ``[body]`` table of sequence.toml (numbers, strings, lists, tables).
    image_format : str
        Image file suffix: png (lossless, default), jpg, bmp, tif.

    Returns
    -------
    Path
        The sequence folder.
    """
    with replacing_folder(path, None, kind="sequence", option="sequence folder") as work:
        _write_sequence_files(work, cameras, frames, groundtruth, fps, body, image_format)
    return Path(path)


def _write_sequence_files(path: Path, cameras, frames, groundtruth, fps, body,
                          image_format) -> None:
    """The files of :func:`write_sequence` in the new empty folder ``path``."""
    cameras = list(cameras)
    if not cameras:
        raise ValueError("write_sequence: no cameras")
    bad = [c.name for c in cameras if c.name in (".", "..") or re.search(r"[/\\]", c.name)]
    if bad:
        raise ValueError(f"write_sequence: camera names {bad} cannot be folder names")
    suffix = "." + image_format.lower().lstrip(".")
    if suffix not in IMAGE_SUFFIXES:
        raise ValueError(f"write_sequence: image_format must be one of {IMAGE_SUFFIXES}, "
                         f"got {image_format!r}")
    if not 0 < fps < np.inf:
        raise ValueError(f"write_sequence: fps must be a positive number, got {fps!r}")
    write_calibration_toml(path / "calibration.toml", cameras)
    settings = {"fps": float(fps), "up_axis": "z", "units": "m"}
    if body:
        settings["body"] = dict(body)
    (path / "sequence.toml").write_text(format_toml(settings), encoding="utf-8")
    folders = [path / "images" / cam.name for cam in cameras]
    for folder in folders:
        folder.mkdir(parents=True)
    n_frames = 0
    for t, views in enumerate(frames):
        if len(views) != len(cameras):
            raise ValueError(f"write_sequence: frame {t} has {len(views)} images for "
                             f"{len(cameras)} cameras")
        for cam, folder, image in zip(cameras, folders, views, strict=True):
            image = np.asarray(image)
            if image.dtype != np.uint8 or image.shape != (cam.height, cam.width, 3):
                raise ValueError(
                    f"write_sequence: frame {t}, camera {cam.name!r}: expected a uint8 image of "
                    f"shape {(cam.height, cam.width, 3)}, got {image.dtype} {image.shape}")
            file = folder / f"{t:06d}{suffix}"
            if not cv2.imwrite(str(file), image):
                raise ValueError(f"write_sequence: OpenCV could not write {file}")
        n_frames += 1
    if n_frames == 0:
        raise ValueError("write_sequence: no frames")
    if groundtruth is not None:
        if groundtruth.n_frames != n_frames:
            raise ValueError(f"write_sequence: ground truth has {groundtruth.n_frames} frames, "
                             f"images {n_frames}")
        # to the nanometre: a rendering computed on another CPU differs only in the last bits,
        # which then do not reach the file (issue #15)
        GroundTruth(np.round(groundtruth.joints, 9), groundtruth.valid).save(
            path / "groundtruth.npz")


def body_shape_for(sequence: SequenceFolder, joints: np.ndarray) -> BodyShape:
    """The subject's body: lengths measured on ``joints``, radii from ``sequence.toml [body]``.

    ``[body]`` may give ``stature_m`` (scales the anthropometric radii), a ``radii`` table of
    ``part = [proximal, distal]`` (metres) and a ``lengths`` table overriding measured lengths.

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
    """
    body = dict(getattr(sequence, "body", {}) or {})
    radii = {k: tuple(v) for k, v in body.get("radii", {}).items()}
    shape = BodyShape.from_joints(joints, stature_m=body.get("stature_m"), radii=radii)
    if body.get("lengths"):
        shape = BodyShape(lengths={**shape.lengths, **body["lengths"]}, radii=shape.radii)
    return shape
