"""TRC marker trajectories (OpenSim, Pose2Sim): a minimal reader and writer.

A TRC file is tab separated: a ``PathFileType`` line, a line of header keys (``DataRate``,
``CameraRate``, ``NumFrames``, ``NumMarkers``, ``Units``, ...) and one of their values, a line
``Frame#  Time  name1  <tab>  <tab>  name2 ...``, a line ``X1 Y1 Z1 X2 ...``, then one row per
frame: frame number, time in seconds and x, y, z per marker. An empty cell is a missing value.
Coordinates stay in the file's units and axes (OpenSim and Pose2Sim write Y up).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eetrack.io.safe_write import write_text

__all__ = ["TRCError", "read_trc", "write_trc"]


class TRCError(ValueError):
    """A TRC file that cannot be read; the message names the file and the problem."""


def _number_or_text(text: str):
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text else value


def _cell(text: str, path: Path, line: int) -> float:
    if not text.strip():
        return np.nan
    try:
        return float(text)
    except ValueError:
        raise TRCError(f"{path}, line {line}: {text!r} is not a number") from None


def read_trc(path) -> tuple[list[str], np.ndarray, np.ndarray, dict]:
    """Read a TRC file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    marker_names : list of str
        The M marker names, in column order.
    times : ndarray of shape (T,)
        Seconds, from the ``Time`` column.
    points : ndarray of shape (T, M, 3)
        Marker positions in the file's units and axes; NaN where a cell is empty.
    metadata : dict
        The header keys and their values (numbers converted), e.g. ``metadata["Units"]``.
    """
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise TRCError(f"{path}: not a TRC file (expected a 'PathFileType' line and 4 headers)")
    keys = lines[1].rstrip("\t").split("\t")
    values = lines[2].rstrip("\t").split("\t")
    if len(keys) != len(values):
        raise TRCError(f"{path}: {len(keys)} header keys but {len(values)} header values")
    metadata = {k.strip(): _number_or_text(v.strip()) for k, v in zip(keys, values, strict=True)}
    columns = lines[3].split("\t")
    if [c.strip() for c in columns[:2]] != ["Frame#", "Time"]:
        raise TRCError(f"{path}, line 4: expected 'Frame#<tab>Time<tab>marker names'")
    names = [c.strip() for c in columns[2:] if c.strip()]
    if metadata.get("NumMarkers", len(names)) != len(names):
        raise TRCError(
            f"{path}: NumMarkers = {metadata['NumMarkers']} but {len(names)} marker names")
    rows = []
    for number, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) > 2 + 3 * len(names) and any(c.strip() for c in cells[2 + 3 * len(names):]):
            raise TRCError(f"{path}, line {number}: more values than 3 x {len(names)} markers")
        rows.append([_cell(c, path, number) for c in cells[1:2 + 3 * len(names)]]
                    + [np.nan] * max(0, 2 + 3 * len(names) - len(cells)))
    if not rows:
        raise TRCError(f"{path}: no data rows")
    data = np.array(rows)
    if np.isnan(data[:, 0]).any():
        raise TRCError(f"{path}: a data row lacks its time")
    return names, data[:, 0], data[:, 1:].reshape(len(rows), len(names), 3), metadata


def write_trc(path, marker_names, times, points, units: str = "m",
              rate_hz: float | None = None, start_frame: int = 0) -> None:
    """Write marker trajectories to a TRC file that OpenSim and :func:`read_trc` read.

    Parameters
    ----------
    path : str or Path
    marker_names : sequence of str
        The M marker names.
    times : ndarray of shape (T,)
        Seconds.
    points : ndarray of shape (T, M, 3)
        Positions in ``units``; NaN is written as an empty cell (missing marker).
    units : str
        ``"m"`` or ``"mm"`` (written to the header, values are not converted).
    rate_hz : float, optional
        Frame rate for the header; defaults to ``1 / median(diff(times))``.
    start_frame : int
        ``OrigDataStartFrame``: the first row's frame in the recording, counted from 0 as
        Pose2Sim writes it (``Frame#`` counts the file's rows from 1, as Pose2Sim's do).
    """
    path = Path(path)
    names = [str(n) for n in marker_names]
    times = np.asarray(times, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    if times.ndim != 1 or points.shape != (times.size, len(names), 3):
        raise ValueError(f"write_trc {path}: points must have shape (T={times.size}, "
                         f"M={len(names)}, 3), got {points.shape}")
    if any(not n or "\t" in n for n in names):
        raise ValueError(f"write_trc {path}: marker names must be non-empty, without tabs")
    if rate_hz is None:
        if times.size < 2:
            raise ValueError(f"write_trc {path}: rate_hz is needed for fewer than 2 frames")
        rate_hz = 1.0 / np.median(np.diff(times))
    rate_hz = float(rate_hz)
    T, M = times.size, len(names)
    header = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
        "\tOrigNumFrames",
        f"{rate_hz!r}\t{rate_hz!r}\t{T}\t{M}\t{units}\t{rate_hz!r}\t{int(start_frame)}\t{T}",
        "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, M + 1)),
    ]
    body = [
        f"{k + 1}\t{time!r}\t" + "\t".join("" if np.isnan(v) else repr(v) for v in row)
        for k, (time, row) in enumerate(zip(times.tolist(), points.reshape(T, -1).tolist(),
                                            strict=True))
    ]
    write_text(path, "\n".join(header + body) + "\n")
