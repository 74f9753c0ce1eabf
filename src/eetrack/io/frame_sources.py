"""Where a sequence's frames come from: one image folder or one video file per camera.

Unsynchronised cameras (:class:`Shifted`, :func:`own_frames`): with a time offset ``o`` (frames)
camera c's own frame ``k`` is the same instant as the reference camera's frame ``k + o``, so its
image for reference frame ``t`` is its own frame ``s = t - o``; a fractional ``s`` blends the two
neighbouring frames linearly (docs/sync.md).

Frames are read on demand and never all loaded: a video is decoded sequentially (a seek only
when frames are skipped), so memory does not grow with the sequence's length. A frame that
decodes a few pixels smaller than calibrated (some codecs drop the last columns) is padded at the
right/bottom edge, which keeps pixel coordinates unchanged.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator
from itertools import pairwise
from pathlib import Path

import cv2
import numpy as np

from eetrack.geometry.cameras import Camera

__all__ = ["IMAGE_SUFFIXES", "VIDEO_SUFFIXES", "ImageFolder", "Resized", "SequenceError",
           "Shifted", "VideoFile", "check_numbering", "checked_offsets", "common_frames",
           "fit_image", "frame_sources", "own_frames", "probe_source", "uncalibrated_source"]


class SequenceError(ValueError):
    """A sequence folder that cannot be used; the message names the file and the problem."""


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv")


#: videos are counted by decoding (grabbing) every frame when they report at most this many
VERIFY_FRAME_COUNT_UP_TO = 5000


#: a decoded video this many pixels narrower/shorter than calibrated is padded (with a warning)
MAX_PAD_PX = 16


def natural_key(path: Path):
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", path.name)]


def fit_image(image: np.ndarray, camera: Camera, where: str, pad: bool = True) -> np.ndarray:
    """Check an image against the calibrated size; pad a slightly smaller one right/bottom."""
    h, w = image.shape[:2]
    W, H = camera.size
    if (w, h) == (W, H):
        return image
    if pad and 0 <= W - w <= MAX_PAD_PX and 0 <= H - h <= MAX_PAD_PX:
        return cv2.copyMakeBorder(image, 0, H - h, 0, W - w, cv2.BORDER_REPLICATE)
    raise SequenceError(f"{where}: image is {w}x{h} but camera {camera.name!r} is calibrated "
                        f"for {W}x{H}")


def check_numbering(folder: Path, files: list[Path]) -> None:
    """Check that the frame numbers of image files count up by one, without gaps or repeats.

    The frame number is the last number in a file's name (``000042.png``, ``cam1_42.jpg``). A
    missing or repeated image would silently put the camera out of step with the others.

    Parameters
    ----------
    folder : Path
        The camera's image folder, for the messages.
    files : list of Path
        Its images, in :func:`natural_key` order.

    Raises
    ------
    SequenceError
        Naming the folder and the missing or repeated number, or a file without a number when
        the others have one.
    """
    numbers = {f: re.findall(r"\d+", f.stem) for f in files}
    unnumbered = [f.name for f, digits in numbers.items() if not digits]
    if len(unnumbered) == len(files):
        return  # names without numbers: ordered by name, nothing to check
    if unnumbered:
        raise SequenceError(f"{folder}: image(s) {unnumbered[:3]} have no frame number in their "
                            "name (the others do): move them out of the camera's folder")
    seen: dict[int, str] = {}
    for f, digits in numbers.items():
        n = int(digits[-1])
        if n in seen:
            raise SequenceError(f"{folder}: frame number {n} appears twice ({seen[n]}, {f.name})")
        seen[n] = f.name
    ordered = sorted(seen)
    for previous, n in pairwise(ordered):
        if n != previous + 1:
            gap = f"{previous + 1}" if n == previous + 2 else f"{previous + 1} to {n - 1}"
            raise SequenceError(f"{folder}: no image for frame number {gap} (between "
                                f"{seen[previous]} and {seen[n]}): the camera would be out of "
                                "step with the others")


class ImageFolder:
    """Frames of one camera as numbered image files (see :func:`check_numbering`)."""

    def __init__(self, camera: Camera, folder: Path):
        self.camera = camera
        self.files = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                            key=natural_key)
        check_numbering(folder, self.files)
        self.n_frames = len(self.files)
        if self.files:
            self.read(0)

    def read(self, t: int) -> np.ndarray:
        """Frame ``t`` (H, W, 3) uint8 BGR."""
        path = self.files[t]
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise SequenceError(f"{path}: unreadable image")
        return fit_image(image, self.camera, str(path), pad=False)

    def sample(self, frames) -> list[np.ndarray]:
        """The given frames (increasing indices)."""
        return [self.read(int(t)) for t in frames]

    def iterate(self, start: int, stop: int, step: int = 1) -> Iterator[np.ndarray]:
        """Frames ``start``, ``start + step``, ... before ``stop``, in order."""
        for t in range(start, stop, step):
            yield self.read(t)

    def close(self) -> None:
        """Nothing to release."""


class VideoFile:
    """Frames of one camera in a video file, read sequentially where possible."""

    def __init__(self, camera: Camera, path: Path):
        self.camera = camera
        self.path = path
        cap = self._open()
        ok, first = cap.read()
        if not ok:
            cap.release()
            raise SequenceError(f"{path}: no frame could be decoded")
        shape = first.shape
        self._padding = None  # said when the first frame is read, not by commands that read none
        if (shape[1], shape[0]) != camera.size:
            fit_image(first, camera, str(path))  # raises unless a few pixels are missing
            self._padding = (f"{path}: decodes as {shape[1]}x{shape[0]} but camera "
                             f"{camera.name!r} is calibrated for {camera.width}x{camera.height}; "
                             "padding the right/bottom edge (pixel coordinates unchanged)")
        reported = header = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if reported <= VERIFY_FRAME_COUNT_UP_TO:
            count = 1
            while cap.grab():
                count += 1
            reported = count
            if count < header:  # a file cut or damaged part-way: named before any other check
                warnings.warn(f"{path}: only {count} of the {header} frames its header lists "
                              "decode (a damaged or truncated video)", stacklevel=3)
        cap.release()
        self.n_frames = reported
        self._cap: cv2.VideoCapture | None = None
        self._next = 0

    def _open(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise SequenceError(f"{self.path}: unreadable video (OpenCV cannot open it)")
        return cap

    def _fitted(self, frame: np.ndarray, t: int) -> np.ndarray:
        """:func:`fit_image` of decoded frame ``t``; the first padded one says so."""
        if self._padding is not None:
            warnings.warn(self._padding, stacklevel=4)
            self._padding = None
        return fit_image(frame, self.camera, f"{self.path} frame {t}")

    def _decode(self, cap: cv2.VideoCapture, t: int) -> np.ndarray:
        ok, frame = cap.read()
        if not ok:
            raise SequenceError(f"{self.path}: frame {t} could not be decoded "
                                f"({self.n_frames} frames expected)")
        return self._fitted(frame, t)

    def read(self, t: int) -> np.ndarray:
        """Frame ``t`` (H, W, 3) uint8 BGR; sequential reads decode without seeking."""
        if self._cap is None:
            self._cap, self._next = self._open(), 0
        if t != self._next:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, t)
        frame = self._decode(self._cap, t)
        self._next = t + 1
        return frame

    def sample(self, frames) -> list[np.ndarray]:
        """The given frames (increasing indices), decoded in one sequential pass.

        Seeking a compressed video decodes from the last key frame every time (over a second
        per seek for a 1080p H.264 or VP9 file); grabbing the frames in between is far cheaper.
        """
        wanted = sorted({int(t) for t in frames})
        cap = self._open()
        out = []
        try:
            for t in range(wanted[-1] + 1 if wanted else 0):
                if not cap.grab():
                    raise SequenceError(f"{self.path}: frame {t} could not be decoded "
                                        f"({self.n_frames} frames expected)")
                if t in wanted:
                    ok, frame = cap.retrieve()
                    if not ok:
                        raise SequenceError(f"{self.path}: frame {t} could not be decoded")
                    out.append(self._fitted(frame, t))
        finally:
            cap.release()
        return out

    def iterate(self, start: int, stop: int, step: int = 1) -> Iterator[np.ndarray]:
        """Frames ``start``, ``start + step``, ... before ``stop``, from a capture of their own.

        The frames in between are grabbed, not decoded.
        """
        cap = self._open()
        try:
            if start:
                cap.set(cv2.CAP_PROP_POS_FRAMES, start)
            for t in range(start, stop):
                if (t - start) % step == 0:
                    yield self._decode(cap, t)
                elif not cap.grab():
                    raise SequenceError(f"{self.path}: frame {t} could not be decoded "
                                        f"({self.n_frames} frames expected)")
        finally:
            cap.release()

    def close(self) -> None:
        """Release the video."""
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def probe_source(path: Path) -> tuple[int, int]:
    """The frame size ``(width, height)`` of an image folder or a video, from its first frame.

    Cheap (one frame decoded): for checking every input before any work.

    Raises
    ------
    SequenceError
        A path that is neither a folder nor a video (:data:`VIDEO_SUFFIXES`), a folder without
        images, an unreadable first image or a video OpenCV cannot open or decode.
    """
    path = Path(path)
    if not path.exists():
        raise SequenceError(f"{path}: no such file or folder")
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                       key=natural_key)
        if not files:
            raise SequenceError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)})")
        first = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
        if first is None:
            raise SequenceError(f"{files[0]}: unreadable image")
    elif path.suffix.lower() in VIDEO_SUFFIXES and path.is_file():
        cap = cv2.VideoCapture(str(path))
        ok, first = cap.read() if cap.isOpened() else (False, None)
        cap.release()
        if not ok:
            raise SequenceError(f"{path}: unreadable video (OpenCV cannot open or decode it)")
    else:
        raise SequenceError(f"{path}: neither a folder of images nor a video file "
                            f"({', '.join(VIDEO_SUFFIXES)})")
    return first.shape[1], first.shape[0]


def uncalibrated_source(path: Path, name: str) -> ImageFolder | VideoFile:
    """The frames of a camera that has no calibration yet: an image folder or a video file.

    The source's :attr:`camera` is a placeholder (named ``name``, of the first frame's size
    (:func:`probe_source`), focal length = width); every frame must have that size.
    """
    path = Path(path)
    w, h = probe_source(path)
    camera = Camera(name, (w, h), [[w, 0, w / 2], [0, w, h / 2], [0, 0, 1]])
    return ImageFolder(camera, path) if path.is_dir() else VideoFile(camera, path)


def frame_sources(path: Path, cameras: list[Camera]) -> list[ImageFolder | VideoFile]:
    """One frame source per camera, from ``images/`` (preferred) or ``videos/``."""
    names = [c.name for c in cameras]
    images, videos = path / "images", path / "videos"
    if images.is_dir():
        found = {d.name: d for d in images.iterdir() if d.is_dir()}
        kind, folder = "image folder", images
    elif videos.is_dir():
        found = {}
        for file in sorted(videos.iterdir()):
            if file.suffix.lower() in VIDEO_SUFFIXES:
                if file.stem in found:
                    raise SequenceError(f"{videos}: several videos for camera {file.stem!r}: "
                                        f"{found[file.stem].name}, {file.name}")
                found[file.stem] = file
        kind, folder = "video", videos
    else:
        raise SequenceError(f"{path}: no images/ or videos/ folder")
    missing = [n for n in names if n not in found]
    if missing:
        raise SequenceError(f"{folder}: no {kind} for calibrated camera(s) {missing} "
                            f"(found {sorted(found)})")
    extra = sorted(set(found) - set(names))
    if extra:
        raise SequenceError(f"{folder}: {kind}(s) {extra} are not cameras of calibration.toml "
                            f"(cameras: {names})")
    if kind == "video":
        return [VideoFile(cam, found[cam.name]) for cam in cameras]
    sources = [ImageFolder(cam, found[cam.name]) for cam in cameras]
    for source, cam in zip(sources, cameras, strict=True):
        if source.n_frames == 0:
            raise SequenceError(f"{found[cam.name]}: no images ({', '.join(IMAGE_SUFFIXES)})")
    return sources


class Resized:
    """Frames of another source resized to a scaled camera (``sequence.toml image_scale``).

    Parameters
    ----------
    source : ImageFolder or VideoFile
    camera : Camera
        The scaled camera (:meth:`eetrack.geometry.cameras.Camera.scaled`): its size is the
        size the frames are resized to (area interpolation).
    """

    def __init__(self, source: ImageFolder | VideoFile, camera: Camera):
        self.source, self.camera = source, camera
        self.n_frames = source.n_frames

    def _resize(self, image: np.ndarray) -> np.ndarray:
        return cv2.resize(image, self.camera.size, interpolation=cv2.INTER_AREA)

    def read(self, t: int) -> np.ndarray:
        """Frame ``t`` at the scaled size."""
        return self._resize(self.source.read(t))

    def sample(self, frames) -> list[np.ndarray]:
        """The given frames at the scaled size."""
        return [self._resize(image) for image in self.source.sample(frames)]

    def iterate(self, start: int, stop: int) -> Iterator[np.ndarray]:
        """Frames ``start`` to ``stop - 1`` at the scaled size."""
        for image in self.source.iterate(start, stop):
            yield self._resize(image)

    def close(self) -> None:
        """Release the underlying source."""
        self.source.close()


#: a time this close to a whole frame is that frame (no blend of a neighbour with weight ~0)
WHOLE_FRAME = 1e-6


def own_frames(times, offset: float, n_frames: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A shifted camera's own frames at reference frames ``times``, for linear interpolation.

    Own time ``s = t - offset``; the value at ``s`` is ``(1 - w) v[lo] + w v[hi]``.

    Parameters
    ----------
    times : array_like of shape (N,)
        Reference frames t.
    offset : float
        The camera's offset o, frames (its frame k is reference frame k + o).
    n_frames : int
        The camera's own frame count (at least 1).

    Returns
    -------
    lo, hi : ndarray of shape (N,), int
        Own frames around ``s``, clamped to ``0 .. n_frames - 1`` (equal at a whole frame).
    w : ndarray of shape (N,)
        The weight of ``hi`` (0 at a whole frame).
    inside : ndarray of shape (N,), bool
        Whether ``s`` lies within the camera's frames (outside, ``lo = hi`` is the nearest end).
    """
    s = np.asarray(times, dtype=np.float64) - float(offset)
    inside = (s >= -WHOLE_FRAME) & (s <= n_frames - 1 + WHOLE_FRAME)
    s = np.clip(s, 0.0, n_frames - 1)
    nearest = np.round(s)
    s = np.where(np.abs(s - nearest) < WHOLE_FRAME, nearest, s)
    lo = np.floor(s).astype(np.int64)
    w = s - lo
    hi = np.where(w > 0, np.minimum(lo + 1, n_frames - 1), lo)
    return lo, hi, np.where(hi == lo, 0.0, w), inside


class Shifted:
    """Frames of an unsynchronised camera in the reference camera's time (see the module).

    Reference frame ``t`` is the source's own frame ``t - offset``, a linear blend of its two
    neighbours for a fractional offset. Frames before the source's first or after its last are
    its first or last (:attr:`SequenceFolder.covered_frames` says where every camera has real
    frames).

    Parameters
    ----------
    source : ImageFolder, VideoFile or Resized
    offset : float
        Frames; positive for a camera started late.
    """

    def __init__(self, source, offset: float):
        self.source, self.offset = source, float(offset)
        self.camera = source.camera
        self.n_frames = source.n_frames

    def _plan(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lo, hi, w, _ = own_frames(times, self.offset, self.n_frames)
        return lo, hi, w

    @staticmethod
    def _blend(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
        return a if w == 0.0 else cv2.addWeighted(a, 1.0 - w, b, w, 0.0)

    def read(self, t: int) -> np.ndarray:
        """Reference frame ``t``."""
        lo, hi, w = self._plan([t])
        first = self.source.read(int(lo[0]))
        return first if w[0] == 0.0 else self._blend(first, self.source.read(int(hi[0])),
                                                     float(w[0]))

    def sample(self, frames) -> list[np.ndarray]:
        """The given reference frames (increasing), the source's decoded in one pass."""
        lo, hi, w = self._plan(list(frames))
        wanted = sorted(set(lo.tolist()) | set(hi[w > 0].tolist()))
        decoded = dict(zip(wanted, self.source.sample(wanted), strict=True))
        return [self._blend(decoded[a], decoded.get(b), f)
                for a, b, f in zip(lo.tolist(), hi.tolist(), w.tolist(), strict=True)]

    def iterate(self, start: int, stop: int) -> Iterator[np.ndarray]:
        """Reference frames ``start`` to ``stop - 1`` in order, the source read sequentially."""
        if stop <= start:
            return
        lo, hi, w = self._plan(range(start, stop))
        stream = self.source.iterate(int(lo.min()), int(hi.max()) + 1)
        held: dict[int, np.ndarray] = {}
        position = int(lo.min())
        for a, b, f in zip(lo.tolist(), hi.tolist(), w.tolist(), strict=True):
            need = b if f > 0 else a
            while position <= need:
                held[position] = next(stream)
                position += 1
            yield self._blend(held[a], held.get(b), f)
            for k in [k for k in held if k < a]:
                del held[k]

    def close(self) -> None:
        """Release the underlying source."""
        self.source.close()


def checked_offsets(offsets: dict, names: list[str], path: Path) -> dict[str, float]:
    """``offsets`` of exactly the cameras ``names``, as finite floats in camera order.

    Raises
    ------
    SequenceError
        Naming ``path``, for a missing or extra camera or an offset that is not a number.
    """
    missing = [n for n in names if n not in offsets]
    extra = sorted(set(offsets) - set(names))
    if missing or extra:
        raise SequenceError(
            f"{path}: the time offsets are of cameras {sorted(offsets)}, but the calibration has "
            f"{names}" + (f" (missing {missing})" if missing else "")
            + (f" (not cameras: {extra})" if extra else ""))
    checked = {}
    for n in names:
        value = offsets[n]
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(
                value):
            raise SequenceError(f"{path}: camera {n!r}'s time offset must be a number of "
                                f"frames, got {value!r}")
        checked[n] = float(value)
    return checked


def common_frames(offsets, n_frames: int) -> range:
    """The reference frames at which every shifted camera has its own frames.

    Parameters
    ----------
    offsets : sequence of float
        Every camera's offset, frames (empty: all frames).
    n_frames : int
        The frame count T of every camera.

    Returns
    -------
    range
        ``max(0, ceil(max o)) .. min(T - 1, floor(T - 1 + min o))``, empty when the offsets
        leave no common instant.
    """
    inside = np.ones(n_frames, bool)
    for offset in offsets:
        inside &= own_frames(np.arange(n_frames), offset, n_frames)[3]
    found = np.flatnonzero(inside)
    return range(int(found[0]), int(found[-1]) + 1) if len(found) else range(0)
