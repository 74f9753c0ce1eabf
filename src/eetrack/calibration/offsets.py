"""The time offsets file of ``eetrack sync`` (``offsets.toml``), read by ``track --offsets``.

::

    # camera c's frame k is the same instant as camera C1's frame k + offset
    reference = "C1"
    [offsets]          # frames, camera name = offset (the reference's is 0)
    C1 = 0.0
    C2 = 3.02
    [uncertainty]      # optional: standard deviation of each offset, frames
    C1 = 0.0
    C2 = 0.03
    [pairs.C1-C2]      # optional: the pairwise estimates behind them (eetrack.calibration.sync)
    ...

Only ``[offsets]`` is read: a file written by hand needs nothing else.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from eetrack.calibration.sync import SyncResult
from eetrack.io.safe_write import write_text
from eetrack.io.tomlfile import format_toml

__all__ = ["OffsetsError", "read_offsets", "write_offsets"]


class OffsetsError(ValueError):
    """An offsets file that cannot be used; the message names the file and the problem."""


def write_offsets(path, result: SyncResult) -> Path:
    """Write ``result`` as an offsets file, atomically.

    Parameters
    ----------
    path : str or Path
    result : SyncResult

    Returns
    -------
    Path
    """
    names = result.camera_names
    data = {
        "reference": names[0],
        "offsets": {n: round(float(o), 4) for n, o in zip(names, result.offsets, strict=True)},
        "uncertainty": {n: round(float(s), 4)
                        for n, s in zip(names, result.uncertainty, strict=True)},
        "pairs": result.pairs,
    }
    header = (f"# eetrack sync: camera c's frame k is the same instant as camera {names[0]}'s "
              "frame k + offset (frames)\n")
    return write_text(path, header + format_toml(data))


def read_offsets(path) -> dict[str, float]:
    """The ``[offsets]`` table of an offsets file: camera name to frames.

    Raises
    ------
    OffsetsError
        Naming the file, when it is missing, not TOML, or has no ``[offsets]`` table of numbers
        (the cameras are checked against the sequence when it is opened with them).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise OffsetsError(f"{path}: no such offsets file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise OffsetsError(f"{path}: not a valid TOML file: {err}") from None
    offsets = data.get("offsets")
    if not isinstance(offsets, dict) or not offsets:
        raise OffsetsError(f"{path}: no [offsets] table (camera name = frames)")
    bad = {k: v for k, v in offsets.items()
           if isinstance(v, bool) or not isinstance(v, int | float) or v != v}
    if bad:
        raise OffsetsError(f"{path}: [offsets] values must be numbers of frames, got {bad}")
    return {str(k): float(v) for k, v in offsets.items()}
