"""HumanEva-I's AVI videos, read with OpenCV: frame counts and frames in increasing order.

Frames are 640x480 BGR (:data:`eetrack.datasets.humaneva.layout.IMAGE_SIZE`) and indexed from 0, as
:meth:`eetrack.datasets.humaneva.sync.Synchronisation.video_index` gives them; :func:`read_video`
grabs
forward to each requested frame instead of seeking.
"""

from __future__ import annotations

from collections.abc import Iterator

import cv2
import numpy as np

from eetrack.datasets.humaneva.layout import IMAGE_SIZE, HumanEvaError

__all__ = ["read_video", "video_frame_count"]


def video_frame_count(path) -> int:
    """Number of frames an AVI reports (its header)."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise HumanEvaError(f"{path}: unreadable video (OpenCV cannot open it)")
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    return n


def read_video(path, indices: np.ndarray) -> Iterator[np.ndarray]:
    """Decode frames of a video in increasing order, grabbing (not seeking) to the first one.

    Parameters
    ----------
    path : str or Path
    indices : ndarray of shape (N,) of int
        0-based, strictly increasing.

    Yields
    ------
    ndarray of shape (480, 640, 3), uint8, BGR
    """
    indices = np.asarray(indices, dtype=np.int64)
    if indices.size and (indices[0] < 0 or np.any(np.diff(indices) <= 0)):
        raise HumanEvaError(f"{path}: video frame indices must be increasing and >= 0")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise HumanEvaError(f"{path}: unreadable video (OpenCV cannot open it)")
    try:
        position = 0
        for index in indices.tolist():
            while position < index:
                if not cap.grab():
                    raise HumanEvaError(f"{path}: video ends before frame {index} (0-based)")
                position += 1
            ok, frame = cap.read()
            if not ok:
                raise HumanEvaError(f"{path}: frame {index} (0-based) could not be decoded")
            position += 1
            if frame.shape[1::-1] != IMAGE_SIZE:
                raise HumanEvaError(f"{path}: frames are {frame.shape[1]}x{frame.shape[0]}, "
                                    f"expected {IMAGE_SIZE[0]}x{IMAGE_SIZE[1]}")
            yield frame
    finally:
        cap.release()
