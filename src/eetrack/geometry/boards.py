"""Calibration boards: ChArUco and checkerboards, their corners in the board's own frame.

A board is given as text, the ``--board`` option of ``eetrack calibrate board``:

``charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT``
    A ChArUco board of ``COLS x ROWS`` squares (OpenCV's ``CharucoBoard((COLS, ROWS), ...)``),
    squares of ``SQUARE_M`` metres, ArUco markers of ``MARKER_M`` metres from the dictionary
    ``DICT`` (``DICT_5X5_100`` or ``5X5_100``, any OpenCV predefined dictionary).
``checkerboard:COLSxROWS:SQUARE_M``
    A plain checkerboard of ``COLS x ROWS`` squares (``COLS != ROWS``): ``(COLS - 1) x
    (ROWS - 1)`` inner corners.

The board frame is OpenCV's: the origin at the outer corner of the first square (top left as
printed), x along the ``COLS`` squares, y along the ``ROWS`` squares (down as printed), z into
the board (away from someone who looks at its printed face); the board is the plane z = 0.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Board", "BoardError", "parse_board"]


class BoardError(ValueError):
    """A board specification that cannot be used; the message names the problem."""


_SPEC = {"charuco": "charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT",
         "checkerboard": "checkerboard:COLSxROWS:SQUARE_M"}


@dataclass(frozen=True)
class Board:
    """A calibration board.

    Parameters
    ----------
    kind : str
        ``"charuco"`` or ``"checkerboard"``.
    cols, rows : int
        Squares along x and along y.
    square_m : float
        Side of a square, metres.
    marker_m : float
        Side of a ChArUco marker, metres (0 for a checkerboard).
    dictionary : str
        The ArUco dictionary's OpenCV name (``"DICT_5X5_100"``; empty for a checkerboard).
    """

    kind: str
    cols: int
    rows: int
    square_m: float
    marker_m: float = 0.0
    dictionary: str = ""

    @property
    def spec(self) -> str:
        """The board as ``--board`` text."""
        size = f"{self.cols}x{self.rows}:{self.square_m:g}"
        if self.kind == "checkerboard":
            return f"checkerboard:{size}"
        return f"charuco:{size}:{self.marker_m:g}:{self.dictionary.removeprefix('DICT_')}"

    @property
    def size_m(self) -> tuple[float, float]:
        """Width (x) and height (y) of the squares' area, metres."""
        return self.cols * self.square_m, self.rows * self.square_m

    @property
    def corners(self) -> np.ndarray:
        """The inner corners in the board frame, shape (N, 3), metres.

        Row ``i`` is ChArUco corner id ``i`` (OpenCV's order), or the ``i``-th corner that
        :func:`cv2.findChessboardCorners` returns for a checkerboard (rows of ``COLS - 1``).
        """
        nx, ny = self.cols - 1, self.rows - 1
        i = np.arange(nx * ny)
        xy = np.stack([i % nx + 1, i // nx + 1], axis=1) * self.square_m
        return np.concatenate([xy, np.zeros((len(i), 1))], axis=1)

    @property
    def n_markers(self) -> int:
        """ArUco markers on the board (ids 0 to ``n_markers - 1``); 0 for a checkerboard."""
        return (self.cols * self.rows) // 2 if self.kind == "charuco" else 0

    def aruco_dictionary(self) -> cv2.aruco.Dictionary:
        """The board's ArUco dictionary."""
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def charuco_board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV ChArUco board (only for ``kind == "charuco"``)."""
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m,
                                      self.aruco_dictionary())

    def image(self, px_per_square: int, margin_squares: float = 0.5) -> np.ndarray:
        """The printed board as a grey image with a white margin, shape (H, W), uint8.

        Pixel ``(j, i)`` covers board coordinates ``((j - m, i - m) + [0, 1)) * square /
        px_per_square`` with ``m = round(margin_squares * px_per_square)``.
        """
        w, h = self.cols * px_per_square, self.rows * px_per_square
        if self.kind == "charuco":
            inner = self.charuco_board().generateImage((w, h), marginSize=0, borderBits=1)
        else:
            yy, xx = np.mgrid[0:h, 0:w] // px_per_square
            inner = np.where((xx + yy) % 2 == 0, 0, 255).astype(np.uint8)
        m = round(margin_squares * px_per_square)
        return cv2.copyMakeBorder(inner, m, m, m, m, cv2.BORDER_CONSTANT, value=255)


def _positive(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise BoardError(f"--board {spec}: {what} must be a number of metres, got {text!r}"
                         ) from None
    if not np.isfinite(value) or value <= 0:
        raise BoardError(f"--board {spec}: {what} must be positive, got {text!r}")
    return value


def parse_board(spec: str) -> Board:
    """A :class:`Board` from its text (the module docstring's forms).

    Raises
    ------
    BoardError
        A malformed text, fewer than 3 x 3 squares (a checkerboard) or 2 x 2 (ChArUco), a
        square checkerboard, markers
        not smaller than squares, an unknown dictionary or one with fewer markers than the board.
    """
    parts = spec.split(":")
    kind = parts[0].lower()
    if kind not in _SPEC or len(parts) != len(_SPEC[kind].split(":")):
        raise BoardError(f"--board {spec}: expected {_SPEC['charuco']} or "
                         f"{_SPEC['checkerboard']}")
    size = re.fullmatch(r"(\d+)[xX](\d+)", parts[1])
    if size is None:
        raise BoardError(f"--board {spec}: COLSxROWS must look like 7x5, got {parts[1]!r}")
    cols, rows = int(size[1]), int(size[2])
    least = 3 if kind == "checkerboard" else 2
    if min(cols, rows) < least:
        raise BoardError(f"--board {spec}: a {kind} needs at least {least}x{least} squares")
    square = _positive(parts[2], "SQUARE_M", spec)
    if kind == "checkerboard":
        if cols == rows:
            raise BoardError(f"--board {spec}: a square checkerboard looks the same turned by a "
                             "quarter: its corners cannot be matched between cameras (use "
                             "COLS != ROWS, or a ChArUco board)")
        return Board("checkerboard", cols, rows, square)
    marker = _positive(parts[3], "MARKER_M", spec)
    if marker >= square:
        raise BoardError(f"--board {spec}: the markers ({marker:g} m) must be smaller than the "
                         f"squares ({square:g} m)")
    name = parts[4].upper()
    name = name if name.startswith("DICT_") else f"DICT_{name}"
    if not name.startswith("DICT_") or not isinstance(getattr(cv2.aruco, name, None), int):
        known = sorted(n.removeprefix("DICT_") for n in dir(cv2.aruco)
                       if n.startswith("DICT_") and n.upper() == n)
        raise BoardError(f"--board {spec}: unknown ArUco dictionary {parts[4]!r} (known: "
                         f"{', '.join(known)})")
    board = Board("charuco", cols, rows, square, marker, name)
    available = board.aruco_dictionary().bytesList.shape[0]
    if board.n_markers > available:
        raise BoardError(f"--board {spec}: the board has {board.n_markers} markers but "
                         f"{name} only {available}")
    return board
