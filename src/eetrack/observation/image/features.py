"""Image features per camera and frame: edge map E^I, its distance transform D^I, foreground.

Edges are Canny edges of the blurred colour channels. When a foreground mask of the subject is
available, edges are kept only near it, which removes the background clutter that a pure chamfer
term (eq. 4) is otherwise attracted to. The mask is either the colour change from a static
background (the per-pixel temporal median of frames spread over the sequence) or the detector's
person mask (``masks.npz``, :mod:`eetrack.io.person_masks`), which also works for a subject who
stands still; ``[features] foreground`` chooses (:meth:`FeatureExtractor.choose_foreground`).
``D^I`` is the Euclidean distance (pixels) to the nearest edge, truncated at ``max_distance_px``
so that a single missing edge cannot dominate the error.

Features of a frame are computed once and kept in a small least-recently-used cache, because the
pose and limb filters evaluate many particles against the same frame. With two or more threads,
:meth:`FeatureExtractor.prefetch` computes the next frame's features in a background thread
while the filters work on the current one (the same values: features depend on the images
alone).
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numba
import numpy as np
from numba import njit, prange

from eetrack.config.configfile import check_fields
from eetrack.observation.image.distance_transform import truncated_distance

__all__ = ["FOREGROUNDS", "FeatureConfig", "FeatureExtractor", "FrameFeatures", "distance_map",
           "edge_map", "median_uint8"]

#: The values of ``[features] foreground``.
FOREGROUNDS = ("auto", "median", "mask", "none")


@dataclass(frozen=True)
class FeatureConfig:
    """Parameters of the image features.

    Attributes
    ----------
    blur_sigma_px : float
        Gaussian blur before edge detection.
    canny_low, canny_high : float
        Canny hysteresis thresholds (grey levels of the blurred image gradient).
    max_distance_px : float
        Truncation of the distance transform D^I.
    foreground : {"auto", "median", "mask", "none"}
        The foreground that gates the edges and feeds the silhouette term: "median" the
        median-background mask, "mask" the detector's person masks (the sequence's
        ``masks.npz``), "none" no foreground, "auto" the first of mask and median that looks
        usable at the start (see :meth:`FeatureExtractor.choose_foreground`).
    background_frames : int
        Frames spread over the sequence used for the median background.
    foreground_threshold : float
        Colour distance (grey levels) from the background above which a pixel is foreground.
    foreground_margin_px : int
        Dilation of the foreground mask before it gates the edges.
    cache_frames : int
        Number of frames whose features are cached.
    """

    blur_sigma_px: float = 1.0
    canny_low: float = 20.0
    canny_high: float = 50.0
    max_distance_px: float = 25.0
    foreground: str = "auto"
    background_frames: int = 40
    foreground_threshold: float = 30.0
    foreground_margin_px: int = 4
    cache_frames: int = 4

    def __post_init__(self):
        if self.foreground not in FOREGROUNDS:
            raise ValueError(f"foreground must be one of {', '.join(FOREGROUNDS)}, got "
                             f"{self.foreground!r}")
        check_fields(self, positive=("max_distance_px",), counts=("background_frames",
                                                                  "cache_frames"),
                     nonnegative=("blur_sigma_px", "canny_low", "canny_high",
                                  "foreground_threshold", "foreground_margin_px"))


@dataclass(frozen=True)
class FrameFeatures:
    """Features of one frame in all cameras.

    Attributes
    ----------
    edges : ndarray of shape (C, H, W) bool
        Edge map E^I.
    distance : ndarray of shape (C, H, W) float32
        Truncated distance transform D^I (pixels).
    outline : ndarray of shape (C, H, W) bool
        The edges that the second chamfer term measures: with foreground gating, the edges on
        the outline of the foreground (texture inside the body is not a model edge); without it,
        all edges.
    foreground : ndarray of shape (C, H, W) bool or None

    Notes
    -----
    ``H, W`` are the largest image size of the cameras. A smaller camera's maps are padded at the
    right and bottom with what lies beyond its image: no edges, no foreground, the truncated
    distance ``max_distance_px``, so that a model point projected there costs the most.
    """

    edges: np.ndarray
    distance: np.ndarray
    outline: np.ndarray
    foreground: np.ndarray | None


def edge_map(image: np.ndarray, config: FeatureConfig) -> np.ndarray:
    """Canny edges of an image, the union over its colour channels.

    A colour boundary between regions of similar brightness (a purple shirt on a grey wall) has
    no grey-level edge, so each channel is searched separately.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) uint8 BGR or (H, W) uint8

    Returns
    -------
    ndarray of shape (H, W) bool
    """
    if config.blur_sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), config.blur_sigma_px)
    channels = [image] if image.ndim == 2 else cv2.split(image)
    edges = None  # the union of the channels' Canny maps (0 or 255 each)
    for channel in channels:
        found = cv2.Canny(channel, config.canny_low, config.canny_high, L2gradient=True)
        edges = found if edges is None else cv2.bitwise_or(edges, found, dst=edges)
    return edges > 0


def distance_map(edges: np.ndarray, max_distance_px: float) -> np.ndarray:
    """Exact Euclidean distance to the nearest edge pixel, truncated.

    Parameters
    ----------
    edges : ndarray of shape (H, W) bool

    Returns
    -------
    ndarray of shape (H, W) float32
    """
    # exact integer squared distances, not cv2.distanceTransform(DIST_MASK_PRECISE), whose last
    # bits depend on OpenCV's thread count (1 thread differs from 2 or more; issue #15)
    return truncated_distance(edges, max_distance_px)


class FeatureExtractor:
    """Per-frame features of a sequence, computed once and cached.

    Use it as a context manager (or call :meth:`close`) when frames are prefetched, so that
    the background thread ends with it.

    Parameters
    ----------
    sequence : eetrack.io.sequence.SequenceFolder
        Any object with ``cameras``, ``n_frames`` and ``image(t, c)`` (and ``person_masks``
        for the "mask" foreground).
    config : FeatureConfig

    Attributes
    ----------
    source : {"median", "mask"} or None
        The foreground in use (None: no foreground).

    Raises
    ------
    ValueError
        For ``foreground = "mask"`` on a sequence without person masks.
    """

    def __init__(self, sequence, config: FeatureConfig | None = None):
        self.sequence = sequence
        self.config = config or FeatureConfig()
        self._cache: OrderedDict[int, FrameFeatures] = OrderedDict()
        self._images: OrderedDict[int, list[np.ndarray]] = OrderedDict()
        # frames being computed in the background: t -> Future of (images, features)
        self._pending: dict[int, Future] = {}
        self._background: ThreadPoolExecutor | None = None
        # one reader at a time per camera: a video file has one decoding position
        self._readers = [threading.Lock() for _ in sequence.cameras]
        self._margin = cv2.getStructuringElement(  # grows and shrinks the foreground mask
            cv2.MORPH_ELLIPSE, (2 * self.config.foreground_margin_px + 1,) * 2)
        self._clean = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))  # opens and closes it
        self.masks = None
        mode = self.config.foreground
        if mode in ("auto", "mask"):
            self.masks = getattr(sequence, "person_masks", None)
            if mode == "mask" and self.masks is None:
                raise ValueError(f'[features] foreground = "mask": {getattr(sequence, "path", "")}'
                                 " has no masks.npz (eetrack detect writes it)")
        self._median_allowed = mode in ("auto", "median")
        self._median: list[np.ndarray] | None = None
        self._median_lock = threading.Lock()
        self.source = {"mask": "mask", "none": None}.get(mode, "median")
        self._nearest_mask = None if self.masks is None else _nearest_present(self.masks.present)

    # ------------------------------------------------------------------ background
    @property
    def background(self) -> list[np.ndarray] | None:
        """Per-camera temporal median of frames spread over the sequence: C arrays (H, W, 3).

        None unless ``foreground`` is "median" or "auto". Computed on first use (an "auto" run
        that takes the person masks never reads its frames), one camera at a time (memory:
        ``background_frames`` images), each read in one pass.
        """
        if not self._median_allowed:
            return None
        with self._median_lock:  # the prefetch thread may ask at the same time
            if self._median is None:
                self._median = self._median_background()
        return self._median

    def _median_background(self) -> list[np.ndarray]:
        """:attr:`background`'s frames read and their medians taken."""
        n = self.sequence.n_frames
        picks = np.unique(np.linspace(0, n - 1, min(n, self.config.background_frames)).round())
        backgrounds = []
        for c in range(len(self.sequence.cameras)):
            with self._readers[c]:
                frames = self.sequence.sample(picks, c)
            backgrounds.append(median_uint8(np.stack(frames)))
        return backgrounds

    @property
    def use_foreground(self) -> bool:
        """Whether a foreground gates the edges and feeds the silhouette term."""
        return self.source is not None

    def foreground_mask(self, t: int, c: int, image: np.ndarray, source: str | None = None
                        ) -> np.ndarray:
        """Foreground of frame ``t``, camera ``c`` (whose image is ``image``).

        "median": colour distance from the median background, opened and closed. "mask": the
        detector's person mask at the image's size; where the detector found nobody in that
        image, the camera's nearest frame that has a mask (all foreground when none has).

        Parameters
        ----------
        source : {"median", "mask"} or None
            The foreground to compute; None: :attr:`source`.

        Returns
        -------
        ndarray of shape (H, W) bool
        """
        if (source or self.source) == "mask":
            size = image.shape[1::-1]
            nearest = self._nearest_mask[t, c]
            if nearest < 0:
                return np.ones(image.shape[:2], dtype=bool)
            return self.masks.mask(nearest, c, size)
        mask = _colour_change(np.ascontiguousarray(image), self.background[c],
                              np.float32(self.config.foreground_threshold))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._clean)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._clean)
        return mask > 0

    def foreground_usable(self, t: int, model_masks: list[np.ndarray], source: str) -> bool:
        """Whether a foreground fits a frame with a known pose.

        A median background is useless when the subject barely moves (the median then contains
        the subject); a person mask, when the detector segmented someone else. A foreground is
        usable when it covers at least half of the model's silhouette in every camera at frame
        ``t``.

        Parameters
        ----------
        model_masks : list of ndarray of shape (H, W) bool
            The known pose's silhouette per camera.
        source : {"median", "mask"}
        """
        for c, model in enumerate(model_masks):
            fg = self.foreground_mask(t, c, self.image(t, c), source)
            if model.sum() == 0 or (fg & model).sum() < 0.5 * model.sum():
                return False
        return True

    def choose_foreground(self, t: int, model_masks: list[np.ndarray]) -> str | None:
        """Settle the "auto" foreground from a frame with a known pose, and return it.

        The detector's person masks when the sequence has them and they are usable
        (:meth:`foreground_usable`), else the median background when it is usable, else none.
        The masks come first: on held-out renders they were as good as or better than the
        median background (``experiments/raw_renders.py``), and on a subject who stands still
        the median holds the subject. The other modes keep
        their foreground. The cache is cleared when the choice changes it.
        """
        if self.config.foreground != "auto":
            return self.source
        candidates = [s for s, have in (("mask", self.masks is not None),
                                        ("median", self._median_allowed)) if have]
        chosen = next((s for s in candidates if self.foreground_usable(t, model_masks, s)), None)
        if chosen != self.source:
            self._collect_all()  # computed with the old foreground
            self.source = chosen
            self._cache.clear()
        return chosen

    # ------------------------------------------------------------------ frames
    def images(self, t: int) -> list[np.ndarray]:
        """The frame ``t`` of every camera (cached with the features)."""
        self._collect(t)
        if t not in self._images:
            self._keep(self._images, t, self._read(t, parallel=True))
        return self._images[t]

    def image(self, t: int, c: int) -> np.ndarray:
        """Frame ``t`` of camera ``c`` (H, W, 3) uint8 BGR."""
        return self.images(t)[c]

    def _read(self, t: int, parallel: bool) -> list[np.ndarray]:
        def read(c):
            with self._readers[c]:
                return self.sequence.image(t, c)
        return _per_camera(read, len(self.sequence.cameras), parallel)

    def _keep(self, cache: OrderedDict, t: int, value) -> None:
        cache[t] = value
        cache.move_to_end(t)
        while len(cache) > self.config.cache_frames:
            cache.popitem(last=False)

    def _camera_features(self, t: int, c: int, image: np.ndarray):
        """(edges, distance, outline, foreground or None) of frame ``t``'s image of camera c."""
        cfg = self.config
        e = edge_map(image, cfg)
        outline, fg = e, None
        if self.use_foreground:
            mask = self.foreground_mask(t, c, image).astype(np.uint8)
            grown = cv2.dilate(mask, self._margin) > 0
            shrunk = cv2.erode(mask, self._margin) > 0
            e &= grown
            outline = e & ~shrunk
            fg = mask > 0
        return e, distance_map(e, cfg.max_distance_px), outline, fg

    def _compute(self, t: int, images: list[np.ndarray] | None, parallel: bool
                 ) -> tuple[list[np.ndarray], FrameFeatures]:
        """The images (read unless given) and features of frame ``t``; no cache is touched."""
        images = self._read(t, parallel) if images is None else images
        edges, dists, outlines, fgs = zip(*_per_camera(
            lambda c: self._camera_features(t, c, images[c]), len(images), parallel),
            strict=True)
        fill = self.config.max_distance_px
        return images, FrameFeatures(_stack_padded(edges, False), _stack_padded(dists, fill),
                                     _stack_padded(outlines, False),
                                     _stack_padded(fgs, False) if self.use_foreground else None)

    def __call__(self, t: int) -> FrameFeatures:
        """Features of frame ``t`` (the cameras in parallel threads when numba has several)."""
        self._collect(t)
        if t not in self._cache:
            images, feats = self._compute(t, self._images.get(t), parallel=True)
            self._keep(self._images, t, images)
            self._keep(self._cache, t, feats)
        self._cache.move_to_end(t)
        return self._cache[t]

    def prefetch(self, t: int) -> None:
        """Start computing frame ``t``'s features in a background thread.

        Only when numba may use two or more threads: the background thread then uses a core
        that the filters' serial parts leave idle, at the lowest priority (Linux), so that it
        does not take a core from the parallel likelihood kernels. The next
        :meth:`__call__` or :meth:`images` of frame ``t`` waits for it and raises what it
        raised. One frame is computed at a time.
        """
        if (numba.get_num_threads() < 2 or t in self._cache or t in self._pending
                or not 0 <= t < self.sequence.n_frames):
            return
        if self._background is None:
            self._background = ThreadPoolExecutor(max_workers=1, initializer=_idle_priority,
                                                  thread_name_prefix="eetrack-features")
        self._pending[t] = self._background.submit(self._compute, t, None, False)

    def _collect(self, t: int) -> None:
        """Move frame ``t``'s background result, if any, into the caches."""
        future = self._pending.pop(t, None)
        if future is not None:
            images, feats = future.result()
            self._keep(self._images, t, images)
            self._keep(self._cache, t, feats)

    def _collect_all(self) -> None:
        """Wait for every background frame and drop it."""
        for future in self._pending.values():
            future.exception()  # waits; an error of an unused frame is not the caller's
        self._pending.clear()

    def close(self) -> None:
        """Wait for the background thread and end it (the caches stay)."""
        self._collect_all()
        if self._background is not None:
            self._background.shutdown(wait=True)
            self._background = None

    def __enter__(self) -> FeatureExtractor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@njit(cache=True, nogil=True)
def _colour_change(image, background, threshold):
    """(H, W) uint8: 1 where the colour distance to the background exceeds ``threshold``.

    The distance is ``sqrt`` of the integer sum of squared channel differences, in float32,
    compared with a float32 threshold (what NumPy does with these dtypes), one pass per pixel.
    """
    H, W = image.shape[:2]
    out = np.empty((H, W), dtype=np.uint8)
    for y in range(H):
        for x in range(W):
            s = 0
            for k in range(image.shape[2]):
                d = np.int32(image[y, x, k]) - np.int32(background[y, x, k])
                s += d * d
            out[y, x] = np.sqrt(np.float32(s)) > threshold
    return out


def median_uint8(stack: np.ndarray) -> np.ndarray:
    """Per-pixel median of a stack of images: ``np.median(stack, axis=0).astype(np.uint8)``.

    Parameters
    ----------
    stack : ndarray of shape (n, H, W, K) uint8, n >= 1

    Returns
    -------
    ndarray of shape (H, W, K) uint8
        The middle value (n odd) or the floor of the mean of the two middle values (n even:
        NumPy's mean, truncated by the cast), found by counting the values of every pixel (3-4
        times faster than :func:`numpy.median` on 40 frames of a static background).
    """
    stack = np.ascontiguousarray(stack)
    if stack.dtype != np.uint8 or stack.ndim != 4 or stack.shape[0] < 1:
        raise ValueError(f"need an (n >= 1, H, W, K) uint8 stack, got {stack.dtype} "
                         f"{stack.shape}")
    return _median_counts(stack, min(stack.shape[1], 4 * numba.get_num_threads()))


@njit(cache=True, nogil=True, parallel=True)
def _median_counts(stack, n_chunks):
    """:func:`median_uint8`: per pixel, a histogram of its n values scanned from their minimum.

    The image rows, in ``n_chunks`` chunks, are shared among numba's threads (one histogram per
    chunk); every pixel's value is computed alone, so the result does not depend on the thread
    count.
    """
    n, H, W, K = stack.shape
    out = np.empty((H, W, K), dtype=np.uint8)
    low, high = (n - 1) // 2, n // 2  # 0-based ranks of the middle values
    for chunk in prange(n_chunks):
        counts = np.zeros(256, dtype=np.int64)
        for y in range(chunk * H // n_chunks, (chunk + 1) * H // n_chunks):
            for x in range(W):
                for k in range(K):
                    v_min, v_max = 255, 0
                    for f in range(n):
                        v = np.int64(stack[f, y, x, k])
                        counts[v] += 1
                        v_min, v_max = min(v_min, v), max(v_max, v)
                    seen, a, b = 0, -1, v_max
                    for v in range(v_min, v_max + 1):
                        seen += counts[v]
                        if a < 0 and seen > low:
                            a = v
                        if seen > high:
                            b = v
                            break
                    for f in range(n):  # clear the bins this pixel used
                        counts[stack[f, y, x, k]] = 0
                    out[y, x, k] = (a + b) // 2
    return out


def _idle_priority() -> None:
    """Give the calling thread the lowest CPU priority (nice 19), where the system allows it.

    On Linux a thread has its own nice value: the prefetching thread then runs on the cores
    that the tracker leaves idle, and at full speed when the tracker waits for it.
    """
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):  # not Linux, or not allowed: the default priority
        pass


def _per_camera(work, n_cameras: int, parallel: bool = True) -> list:
    """``[work(c) for c in range(n_cameras)]``, in threads when numba may use several.

    Decoding (OpenCV), Canny and the compiled distance transform release the GIL; the results
    do not depend on the number of threads. ``parallel=False``: one camera after the other.
    """
    threads = min(numba.get_num_threads(), n_cameras) if parallel else 1
    if threads <= 1:
        return [work(c) for c in range(n_cameras)]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(work, range(n_cameras)))


def _stack_padded(maps: list[np.ndarray], fill) -> np.ndarray:
    """Per-camera maps of shape (H_c, W_c) as one array (C, max H_c, max W_c), padded with ``fill``.

    Cameras of different image sizes share :class:`FrameFeatures`; the padding lies right of and
    below each smaller image.
    """
    H = max(m.shape[0] for m in maps)
    W = max(m.shape[1] for m in maps)
    if all(m.shape == (H, W) for m in maps):  # nothing to pad
        return np.stack(maps)
    out = np.full((len(maps), H, W), fill, dtype=maps[0].dtype)
    for c, m in enumerate(maps):
        out[c, :m.shape[0], :m.shape[1]] = m
    return out


def _nearest_present(present: np.ndarray) -> np.ndarray:
    """Per frame and camera, the nearest frame of that camera with a mask (-1: none has).

    Parameters
    ----------
    present : ndarray of shape (T, C) bool

    Returns
    -------
    ndarray of shape (T, C) int
    """
    T, C = present.shape
    nearest = np.full((T, C), -1)
    for c in range(C):
        have = np.flatnonzero(present[:, c])
        if len(have):
            after = np.clip(np.searchsorted(have, np.arange(T)), 0, len(have) - 1)
            before = np.clip(after - 1, 0, len(have) - 1)
            pick = np.where(np.abs(have[before] - np.arange(T)) <= np.abs(have[after] -
                                                                         np.arange(T)),
                            have[before], have[after])
            nearest[:, c] = pick
    return nearest
