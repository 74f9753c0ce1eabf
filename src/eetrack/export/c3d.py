"""C3D marker files, written through ezc3d.

The library. Two maintained C3D packages are on PyPI: ``ezc3d`` (pyomeca; a C++ core with Python
bindings, numpy its only dependency, wheels for Linux, macOS and Windows on CPython 3.10-3.13,
about 1.2 MB) and ``c3d`` (py-c3d, pure Python, 31 kB). eetrack uses ezc3d: its writer stores a
missing point as the C3D standard asks (coordinates 0, residual -1) and its reader gives NaN for
it, whereas py-c3d 0.6 leaves the previous frame's coordinates under a missing point (it reuses its
frame buffer) and warns on every file that has no analog channels. ezc3d's wheel also unpacks its
source tree (``CMakeLists.txt``, ``include/``, ...) into the environment's root folder, which is
harmless.

What is written: one point per marker, labelled (``POINT:LABELS``), at the frame rate
(``POINT:RATE``), in millimetres (``POINT:UNITS = "mm"``, the usual C3D unit; the caller's metres
are multiplied by 1000), as 32-bit floats (``POINT:SCALE = -1``), with no analog channels. A point
whose coordinates are not finite is missing: residual -1, coordinates 0. Valid points have
residual 0. The axes are those of the points given (eetrack: the Z-up world, which is also the
usual C3D laboratory frame).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from eetrack.io.safe_write import atomic_path

__all__ = ["C3D_UNITS", "write_c3d"]

#: the point unit of the files written
C3D_UNITS = "mm"
_MM_PER_M = 1000.0


def write_c3d(path, labels, points_m: np.ndarray, rate_hz: float, first_frame: int = 1) -> Path:
    """Write marker trajectories to a C3D file (module docstring).

    Parameters
    ----------
    path : str or Path
        The file to write (any suffix).
    labels : sequence of str
        The M point labels.
    points_m : ndarray of shape (T, M, 3)
        Positions in metres; non-finite rows are written as missing points.
    rate_hz : float
        Frames per second.
    first_frame : int
        The number of the first frame in the header (1-based, the C3D convention).

    Returns
    -------
    Path
        ``path``.
    """
    try:
        import ezc3d
    except ImportError:
        raise ValueError(f"{path}: writing C3D needs the ezc3d package (pip install ezc3d)"
                         ) from None

    path = Path(path)
    labels = [str(n) for n in labels]
    points = np.asarray(points_m, dtype=np.float64)
    if points.ndim != 3 or points.shape[1:] != (len(labels), 3) or points.shape[0] < 1:
        raise ValueError(f"{path}: points must have shape (T >= 1, M={len(labels)}, 3), got "
                         f"{points.shape}")
    if not (0 < rate_hz < np.inf) or first_frame < 1:
        raise ValueError(f"{path}: the rate ({rate_hz}) must be positive and the first frame "
                         f"({first_frame}) at least 1")
    T, M = points.shape[:2]
    valid = np.isfinite(points).all(axis=-1)  # (T, M)
    data = np.zeros((4, M, T))  # ezc3d's layout: homogeneous xyz1 x points x frames
    data[:3] = np.where(valid[..., None], points * _MM_PER_M, 0.0).transpose(2, 1, 0)
    data[3] = 1.0
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(rate_hz)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = labels
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [C3D_UNITS]
    c3d["header"]["points"]["first_frame"] = first_frame - 1  # ezc3d counts from 0
    c3d["data"]["points"] = data
    c3d["data"]["meta_points"] = {"residuals": np.where(valid.T, 0.0, -1.0)[None],
                                  "camera_masks": np.zeros((7, M, T), dtype=bool)}
    # ezc3d appends ".c3d" to other names: write the temporary file under a name ending in .c3d
    with atomic_path(path) as temporary:
        written = (temporary if temporary.suffix.lower() == ".c3d"
                   else temporary.with_name(temporary.name + ".c3d"))
        try:
            c3d.write(str(written))
            os.replace(written, temporary)
        finally:
            if written != temporary:
                written.unlink(missing_ok=True)
    return path
