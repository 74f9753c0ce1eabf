"""Finding a calibration board in every frame of every camera.

ChArUco boards: OpenCV's ArUco markers, then :class:`cv2.aruco.CharucoDetector` interpolates the
chessboard corners between the markers of the board (any subset of corners, sub-pixel). Markers
of the dictionary whose ids the board does not have are counted: a camera that sees such markers
but never the board has most likely been given the wrong ``--board``. Checkerboards:
:func:`cv2.findChessboardCornersSB` (all corners or none) in the frames that the fast
:func:`cv2.checkChessboard` passes (it misses about one board in ten; the sector-based detector
alone takes about 0.3 s a frame).

A camera's frames are an image folder (numbered images, in order) or a video; frame ``k`` of
every camera is the same instant (synchronised cameras), and ``step`` keeps every ``step``-th
frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from eetrack.geometry.boards import Board
from eetrack.io.frame_sources import uncalibrated_source

__all__ = ["MIN_CORNERS", "CalibrationFailed", "CameraDetections", "detect_camera",
           "find_board"]

#: fewer corners than this in a frame do not count as a view of the board
MIN_CORNERS = 6


class CalibrationFailed(ValueError):
    """A calibration that cannot be made from the input; the message names camera and cause."""


@dataclass
class CameraDetections:
    """The board's corners found in one camera's frames.

    Attributes
    ----------
    name : str
        The camera's name (its folder's name or its video's stem).
    size : tuple of int
        Image ``(width, height)``.
    frames : list of int
        Frame numbers with a view of the board (at least :data:`MIN_CORNERS` corners).
    ids : list of ndarray of shape (n,), int
        Per view, the corners found (rows of :attr:`Board.corners`).
    pixels : list of ndarray of shape (n, 2)
        Per view, their pixel positions.
    n_frames : int
        Frames examined.
    foreign_markers : set of int
        Ids of the dictionary's markers seen that the board does not have.
    marker_frames : int
        Frames in which some of the board's own markers were seen (ChArUco).
    """

    name: str
    size: tuple
    frames: list = field(default_factory=list)
    ids: list = field(default_factory=list)
    pixels: list = field(default_factory=list)
    n_frames: int = 0
    foreign_markers: set = field(default_factory=set)
    marker_frames: int = 0


class _Finder:
    """The OpenCV detectors of one board, made once."""

    def __init__(self, board: Board):
        self.board = board
        if board.kind == "charuco":
            self.markers = cv2.aruco.ArucoDetector(board.aruco_dictionary())
            self.charuco = cv2.aruco.CharucoDetector(board.charuco_board())
            self.cv_board = self.charuco.getBoard()

    def __call__(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray, set, int]:
        return find_board(grey, self.board, self)


def find_board(grey: np.ndarray, board: Board, finder: _Finder | None = None):
    """The board's corners in one image.

    Parameters
    ----------
    grey : ndarray of shape (H, W), uint8
    board : Board
    finder : optional
        The detectors of ``board`` (made here when not given).

    Returns
    -------
    ids : ndarray of shape (n,), int
        Corners found (rows of ``board.corners``); empty when fewer than :data:`MIN_CORNERS`
        or, for ChArUco, when they all lie on one line.
    pixels : ndarray of shape (n, 2)
    foreign : set of int
        Ids of markers of the dictionary that the board does not have.
    own : int
        How many of the board's own markers were seen (0 for a checkerboard).
    """
    finder = finder or _Finder(board)
    none = np.zeros(0, np.int64), np.zeros((0, 2))
    if board.kind == "checkerboard":
        pattern = (board.cols - 1, board.rows - 1)
        if not cv2.checkChessboard(grey, pattern):  # a fast screen: SB takes ~0.3 s an image
            return *none, set(), 0
        found, corners = cv2.findChessboardCornersSB(grey, pattern, flags=cv2.CALIB_CB_ACCURACY)
        if not found:
            return *none, set(), 0
        return np.arange(len(corners)), corners.reshape(-1, 2).astype(np.float64), set(), 0
    marker_corners, marker_ids, _ = finder.markers.detectMarkers(grey)
    if marker_ids is None:
        return *none, set(), 0
    marker_ids = marker_ids.ravel()
    own = marker_ids < board.n_markers
    foreign = {int(i) for i in marker_ids[~own]}
    if not own.any():
        return *none, foreign, 0
    kept = [c for c, keep in zip(marker_corners, own, strict=True) if keep]
    corners, ids, _, _ = finder.charuco.detectBoard(
        grey, markerCorners=kept, markerIds=marker_ids[own].reshape(-1, 1).astype(np.int32))
    if ids is None or len(ids) < MIN_CORNERS:
        return *none, foreign, int(own.sum())
    ids = ids.ravel().astype(np.int64)
    if finder.cv_board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return *none, foreign, int(own.sum())
    return ids, corners.reshape(-1, 2).astype(np.float64), foreign, int(own.sum())


def detect_camera(path, board: Board, step: int = 1, name: str | None = None,
                  progress=None) -> CameraDetections:
    """Find the board in every ``step``-th frame of one camera.

    Parameters
    ----------
    path : str or Path
        An image folder or a video file.
    board : Board
    step : int
        Keep frames 0, step, 2 step, ...
    name : str, optional
        The camera's name; default the folder's name or the video's stem.
    progress : callable, optional
        Called with ``(done, total)`` frames now and then.

    Returns
    -------
    CameraDetections
        ``frames`` in source frame numbers.

    Raises
    ------
    SequenceError
        An unreadable folder, image or video (one line naming it).
    """
    path = Path(path)
    name = name or (path.name if path.is_dir() else path.stem)
    source = uncalibrated_source(path, name)
    out = CameraDetections(name=name, size=source.camera.size)
    finder = _Finder(board)
    try:
        for k, image in enumerate(source.iterate(0, source.n_frames, step)):
            frame = k * step
            grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
            ids, pixels, foreign, own = finder(grey)
            out.foreign_markers |= foreign
            out.marker_frames += own >= 2
            out.n_frames += 1
            if len(ids):
                out.frames.append(frame)
                out.ids.append(ids)
                out.pixels.append(pixels)
            if progress is not None and k % 50 == 0:
                progress(frame, source.n_frames)
    finally:
        source.close()
    return out
