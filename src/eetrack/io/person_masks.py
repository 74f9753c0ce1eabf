"""Person masks of a sequence: the detector's segmentation of every image, stored as ``masks.npz``.

BlazePose (:mod:`eetrack.observation.keypoints.detectors`) segments the person it finds. The masks
serve as
a foreground where a median background cannot (a subject who stands still is part of the median):
:class:`eetrack.observation.image.features.FeatureExtractor` gates the edges with them and the
silhouette term measures them (``[features] foreground = "mask"``, or ``"auto"``).

Storage. A mask is kept at a reduced resolution, its long side at most :data:`MASK_LONG_SIDE`
pixels (BlazePose's segmentation is 256 x 256 to begin with), one bit per pixel
(:func:`numpy.packbits` along the rows), in a compressed ``.npz``: a 1000-frame 4-camera trial
takes a few megabytes whatever its video resolution. :meth:`PersonMasks.mask` scales a mask back to
the image size. An image in which nobody was detected has no mask (``present`` is False there),
which is not the same as an empty one.

File ``masks.npz`` (:func:`save_masks`, :func:`load_masks`): arrays ``bits`` (T, C, h, ceil(w/8))
uint8, ``present`` (T, C) bool, and ``metadata``, JSON with ``camera_names``, ``image_sizes`` (per
camera ``[W, H]`` of the recorded resolution), ``mask_size`` (``[w, h]``) and ``detector``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from eetrack.io.frame_sources import own_frames
from eetrack.io.npzfile import read_arrays
from eetrack.io.safe_write import atomic_path

__all__ = ["MASKS_FILE", "MASK_LONG_SIDE", "MaskError", "PersonMasks", "load_masks",
           "mask_size_for", "save_masks"]

#: The file name of a sequence's person masks.
MASKS_FILE = "masks.npz"
#: The long side of a stored mask, pixels.
MASK_LONG_SIDE = 256


class MaskError(ValueError):
    """Person masks that cannot be used; the message names the file and the problem."""


def mask_size_for(image_size: tuple[int, int]) -> tuple[int, int]:
    """The stored ``(w, h)`` of the masks of images of ``image_size`` ``(W, H)``."""
    W, H = image_size
    factor = min(1.0, MASK_LONG_SIDE / max(W, H))
    return max(1, round(W * factor)), max(1, round(H * factor))


@dataclass(frozen=True, eq=False)
class PersonMasks:
    """Every camera's person mask of one sequence, at the stored resolution.

    Parameters
    ----------
    bits : ndarray of shape (T, C, h, ceil(w / 8)) uint8
        The masks, packed along the rows (:func:`numpy.packbits`).
    present : ndarray of shape (T, C) bool
        Whether the detector found the person (and so made a mask) in that image.
    mask_size : (int, int)
        ``(w, h)`` of a stored mask.
    image_sizes : tuple of (int, int)
        Per camera, the ``(W, H)`` of the images the masks belong to (recorded resolution).
    camera_names : tuple of str
    detector : str
    """

    bits: np.ndarray
    present: np.ndarray
    mask_size: tuple[int, int]
    image_sizes: tuple[tuple[int, int], ...]
    camera_names: tuple[str, ...]
    detector: str = "mediapipe"

    @classmethod
    def from_masks(cls, masks: np.ndarray, present: np.ndarray, image_sizes, camera_names,
                   detector: str = "mediapipe") -> PersonMasks:
        """Pack boolean masks of shape (T, C, h, w)."""
        masks = np.asarray(masks, dtype=bool)
        h, w = masks.shape[2:]
        return cls(np.packbits(masks, axis=-1), np.asarray(present, dtype=bool), (w, h),
                   tuple(tuple(int(v) for v in s) for s in image_sizes), tuple(camera_names),
                   detector)

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return self.bits.shape[0]

    def shifted(self, offsets) -> PersonMasks:
        """The masks in the reference camera's time (see :mod:`eetrack.io.frame_sources`).

        Camera c's mask at reference frame t is that of its own frame nearest ``t - offsets[c]``;
        none outside its frames.

        Parameters
        ----------
        offsets : sequence of float of length C
            Frames, camera order.
        """
        bits, present = np.empty_like(self.bits), np.empty_like(self.present)
        times = np.arange(self.n_frames)
        for c, offset in enumerate(offsets):
            lo, hi, w, inside = own_frames(times, offset, self.n_frames)
            nearest = np.where(w > 0.5, hi, lo)
            bits[:, c], present[:, c] = self.bits[nearest, c], self.present[nearest, c] & inside
        return PersonMasks(bits, present, self.mask_size, self.image_sizes, self.camera_names,
                           self.detector)

    def stored(self, t: int, c: int) -> np.ndarray:
        """The mask of frame ``t``, camera ``c`` at the stored size: (h, w) bool."""
        w = self.mask_size[0]
        return np.unpackbits(self.bits[t, c], axis=-1, count=w).astype(bool)

    def mask(self, t: int, c: int, size: tuple[int, int]) -> np.ndarray | None:
        """The mask of frame ``t``, camera ``c`` scaled to an image of ``size`` ``(W, H)``.

        Returns
        -------
        ndarray of shape (H, W) bool, or None
            None where nobody was detected.
        """
        if not self.present[t, c]:
            return None
        small = self.stored(t, c).astype(np.uint8) * 255
        # bilinear then a threshold at half: a smoother outline than nearest-neighbour pixels
        return cv2.resize(small, tuple(int(v) for v in size),
                          interpolation=cv2.INTER_LINEAR) >= 128


def save_masks(path, masks: PersonMasks) -> Path:
    """Write ``masks.npz`` atomically (:func:`eetrack.io.safe_write.atomic_path`)."""
    path = Path(path)
    metadata = {"camera_names": list(masks.camera_names), "detector": masks.detector,
                "mask_size": list(masks.mask_size),
                "image_sizes": [list(s) for s in masks.image_sizes]}
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, bits=masks.bits, present=masks.present,
                            metadata=np.array(json.dumps(metadata)))
    return path


def load_masks(path) -> PersonMasks:
    """Read a file of :func:`save_masks`.

    Raises
    ------
    MaskError
        Naming the file, when it is unreadable, lacks an array or its metadata, or its arrays do
        not fit together.
    """
    path = Path(path)
    arrays = read_arrays(path, MaskError)
    missing = [k for k in ("bits", "present", "metadata") if k not in arrays]
    if missing:
        raise MaskError(f"{path}: missing array(s) {missing} (found {sorted(arrays)})")
    try:
        metadata = json.loads(str(arrays["metadata"]))
        names = tuple(str(n) for n in metadata["camera_names"])
        w, h = (int(v) for v in metadata["mask_size"])
        sizes = tuple((int(a), int(b)) for a, b in metadata["image_sizes"])
        detector = str(metadata.get("detector", "unknown"))
    except (ValueError, KeyError, TypeError) as err:
        raise MaskError(f"{path}: malformed metadata ({type(err).__name__}: {err})") from None
    bits, present = arrays["bits"], arrays["present"]
    C = len(names)
    if (bits.dtype != np.uint8 or bits.ndim != 4 or bits.shape[1:] != (C, h, -(-w // 8))
            or present.dtype != bool or present.shape != bits.shape[:2] or len(sizes) != C):
        raise MaskError(f"{path}: arrays of shapes bits {bits.shape} {bits.dtype}, present "
                        f"{present.shape} {present.dtype} do not fit {C} cameras of "
                        f"{w}x{h} masks")
    return PersonMasks(bits, present, (w, h), sizes, names, detector)
