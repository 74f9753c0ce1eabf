"""HumanEva-I synchronisation: the ``.ofs`` files and the official multi-camera rule (§4).

Section numbers (§) refer to ``docs/humaneva-format.md``. A camera's ``.ofs`` gives its first
image frame, that frame's mocap row and the mocap rows per image frame (:class:`SyncOffsets`). A
*synced frame* ``k = 1, 2, ...`` (the numbers of the dataset's partitions, §8) is at the
fractional, 1-based mocap row ``t_k = T0 + (k - 1) S`` and at the 1-based video frame
``start_c + k - 1`` of camera ``c`` (0-based ``start_c + k - 2``, the ``aviread`` / VideoPose3D
convention), with ``T0, S, start_c`` from the official multi-camera rule over every camera whose
``.ofs`` is present (:func:`synchronise`, :class:`Synchronisation`). Because the XVID decoder
repeated the first video frames, synced frames 1-5 of trials 1 and 2 are never used
(:data:`eetrack.datasets.humaneva.layout.XVID_SKIP`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eetrack.datasets.humaneva.layout import CAMERAS, HumanEvaError, require_file

__all__ = ["SyncOffsets", "Synchronisation", "read_ofs", "synchronise"]


def _numbers(path: Path, count: int, what: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in require_file(path, what).read_text().split()])
    except (ValueError, UnicodeDecodeError) as err:
        raise HumanEvaError(f"{path}: {what} must hold only numbers: {err}") from None
    if values.shape != (count,) or not np.isfinite(values).all():
        raise HumanEvaError(f"{path}: {what} must hold {count} finite numbers, got {values.size}")
    return values


@dataclass(frozen=True)
class SyncOffsets:
    """One camera's ``.ofs``: first image frame, its mocap row and mocap rows per image frame."""

    image_start: float
    mocap_start: float
    mocap_per_image: float

    def mocap_row(self, image_frame):
        """1-based (fractional) mocap row of 1-based image frames: ``mc_st + (i - im_st) mc_sc``.

        Parameters
        ----------
        image_frame : float or ndarray of shape (N,)

        Returns
        -------
        float or ndarray of shape (N,)
        """
        frames = np.asarray(image_frame, dtype=np.float64)
        return self.mocap_start + (frames - self.image_start) * self.mocap_per_image


def read_ofs(path) -> SyncOffsets:
    """Read a ``.ofs`` synchronisation file (three numbers, §4)."""
    path = Path(path)
    im_st, mc_st, mc_sc = _numbers(path, 3, "sync file (im_st mc_st mc_sc)")
    if mc_sc <= 0:
        raise HumanEvaError(f"{path}: mocap rows per image frame must be positive, got {mc_sc}")
    return SyncOffsets(im_st, mc_st, mc_sc)


@dataclass(frozen=True)
class Synchronisation:
    """Synced frames ``k = 1, 2, ...`` of a multi-camera trial (official rule, §4).

    Attributes
    ----------
    mocap_start : float
        ``T0``, the 1-based mocap row of synced frame 1.
    mocap_per_frame : float
        ``S``, mocap rows per synced frame (the mean ``mc_sc``).
    video_start : dict of str to int
        ``start_c``, the 1-based video frame of synced frame 1 per camera.
    """

    mocap_start: float
    mocap_per_frame: float
    video_start: dict[str, int]

    def mocap_time(self, k) -> np.ndarray:
        """1-based fractional mocap rows ``T0 + (k - 1) S`` of synced frames ``k`` (N,) -> (N,)."""
        return self.mocap_start + (np.asarray(k, dtype=np.float64) - 1.0) * self.mocap_per_frame

    def video_index(self, camera: str, k) -> np.ndarray:
        """0-based video frame indices ``start_c + k - 2`` of synced frames ``k`` (N,) -> (N,)."""
        return self.video_start[camera] + np.asarray(k, dtype=np.int64) - 2

    def last_frame(self, n_mocap_rows: int, n_video_frames: Mapping[str, int]) -> int:
        """Last synced frame with mocap (``floor((rows - T0) / S)``) and every camera's video."""
        last = int(np.floor((n_mocap_rows - self.mocap_start) / self.mocap_per_frame))
        for camera, n in n_video_frames.items():
            last = min(last, n - self.video_start[camera])
        return last


def synchronise(offsets: Mapping[str, SyncOffsets]) -> Synchronisation:
    """The official multi-camera synchronisation (``sync_stream``, §4).

    Parameters
    ----------
    offsets : mapping of str to SyncOffsets
        Per camera; used in :data:`eetrack.datasets.humaneva.layout.CAMERAS` order (C1, C2, C3,
        BW1..BW4). Give every camera of the trial to reproduce the dataset's frame numbers.

    Returns
    -------
    Synchronisation
    """
    unknown = sorted(set(offsets) - set(CAMERAS))
    if unknown or not offsets:
        raise HumanEvaError(f"synchronise: need offsets of cameras among {CAMERAS}, "
                            f"got {sorted(offsets)}")
    order = [c for c in CAMERAS if c in offsets]
    first = offsets[order[0]]
    T0, S = first.mocap_start, 0.0
    start = {}
    for camera in order:
        o = offsets[camera]
        start[camera] = o.image_start + (T0 - o.mocap_start) / o.mocap_per_image
        S += o.mocap_per_image
    S /= len(order)
    lowest = min(start.values())
    T0 -= S * (lowest - 1.0)
    start = {c: s - lowest + 1.0 for c, s in start.items()}
    if T0 < 1.0:
        start = {c: s - (T0 - 1.0) / S for c, s in start.items()}
        T0 = 1.0
    # MATLAB's round (halves away from zero; every start is >= 1 here)
    return Synchronisation(float(T0), float(S),
                           {c: int(np.floor(s + 0.5)) for c, s in start.items()})
