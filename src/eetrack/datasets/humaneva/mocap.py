"""HumanEva-I mocap ``.mat`` files (§2): marker trajectories and their point labels.

Section numbers (§) refer to ``docs/humaneva-format.md``. A file holds ``Markers`` (frames x
points x 3, millimetres; a point that was not reconstructed is (0, 0, 0), :func:`is_missing`) and
``ParameterGroup``, whose POINT/LABELS name the points; labels are POINT/LABELS followed by
LABELS2, ... (C3D files with over 255 points). :func:`read_mocap` returns the markers in metres
(:class:`Mocap`), whose :meth:`Mocap.find` is the official label lookup.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.io

from eetrack.datasets.humaneva.layout import HumanEvaError, require_file

__all__ = ["Mocap", "is_missing", "read_mocap"]

MAT_VARIABLES = ("Markers", "ParameterGroup")


def _text(value) -> str:
    """A MATLAB char row or a cell holding one, as loaded by scipy, as ``str`` ('' if empty)."""
    while isinstance(value, np.ndarray) and value.dtype == object:
        if value.size != 1:
            return ""
        value = value.flat[0]
    if isinstance(value, np.ndarray):
        return "".join(str(v) for v in value.ravel()) if value.size else ""
    return str(value)


def _field(record, name: str, where: str):
    names = record.dtype.names or ()
    if name not in names:
        raise HumanEvaError(f"{where}: struct lacks field {name!r} (has {list(names)})")
    return record[name]


def _labels(parameter_group, where: str) -> tuple[str, ...]:
    """POINT/LABELS: the last group named like POINT (§2.2), its LABELS (then LABELS2, ...)."""
    groups = np.asarray(parameter_group)
    if groups.dtype.names is None:
        raise HumanEvaError(f"{where}: ParameterGroup is not a struct array")
    points = [g for g in groups.ravel() if "POINT" in _text(_field(g, "name", where))]
    if not points:
        raise HumanEvaError(f"{where}: ParameterGroup has no POINT group")
    parameters = np.asarray(_field(points[-1], "Parameter", where))
    if parameters.dtype.names is None:
        raise HumanEvaError(f"{where}: POINT group has no parameters")
    found = {}
    for p in parameters.ravel():
        match = re.fullmatch(r"LABELS(\d*)", _text(_field(p, "name", where)).strip())
        if match:
            found[int(match[1] or 1)] = p
    if not found:
        raise HumanEvaError(f"{where}: POINT group has no LABELS parameter")
    labels = []
    for number in sorted(found):
        data = np.asarray(_field(found[number], "data", where))
        if data.dtype != object:
            raise HumanEvaError(f"{where}: POINT/LABELS data must be a cell array of labels")
        labels += [_text(v).strip() for v in data.ravel()]
    return tuple(labels)


@dataclass(frozen=True, eq=False)
class Mocap:
    """Marker trajectories of one ``.mat`` file.

    Attributes
    ----------
    markers : ndarray of shape (F, P, 3)
        Metres; a point that was not reconstructed is (0, 0, 0).
    labels : tuple of str
        The P point labels (POINT/LABELS), in column order.
    path : Path
    """

    markers: np.ndarray
    labels: tuple[str, ...]
    path: Path

    @property
    def n_rows(self) -> int:
        """F, the number of mocap rows (frames)."""
        return self.markers.shape[0]

    def find(self, name: str) -> int | None:
        """The official label lookup (§2.2): the first label containing ``name`` or contained in it.

        Returns
        -------
        int or None
            The column, None when no label matches.
        """
        for i, label in enumerate(self.labels):
            if label and (name in label or label in name):
                return i
        return None

    def column(self, name: str) -> int:
        """:meth:`find`, raising a HumanEvaError when no label matches."""
        column = self.find(name)
        if column is None:
            raise HumanEvaError(f"{self.path}: no point labelled {name!r} in POINT/LABELS")
        return column


def read_mocap(path) -> Mocap:
    """Read a HumanEva mocap ``.mat`` (§2): ``Markers`` and the POINT/LABELS of ``ParameterGroup``.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Mocap
        Markers converted from millimetres to metres.

    Raises
    ------
    HumanEvaError
        A missing file or variable, an unreadable file, ``Markers`` not of shape (F, P, 3) or not
        finite, no POINT/LABELS, or a label count different from P.
    """
    path = require_file(Path(path), "mocap file")
    try:
        mat = scipy.io.loadmat(str(path))
    except NotImplementedError:
        raise HumanEvaError(f"{path}: MATLAB v7.3 (HDF5) files are not supported; save it again "
                            "with save(..., '-v7')") from None
    except (ValueError, OSError, TypeError) as err:
        raise HumanEvaError(f"{path}: not a readable MAT file: {err}") from None
    missing = [v for v in MAT_VARIABLES if v not in mat]
    if missing:
        raise HumanEvaError(f"{path}: missing variable(s) {missing} "
                            f"(found {sorted(k for k in mat if not k.startswith('__'))})")
    markers = np.asarray(mat["Markers"])
    if markers.ndim != 3 or markers.shape[2] != 3 or markers.shape[0] < 1:
        raise HumanEvaError(f"{path}: Markers must have shape (frames, points, 3), "
                            f"got {markers.shape}")
    if not np.issubdtype(markers.dtype, np.number) or not np.isfinite(markers).all():
        raise HumanEvaError(f"{path}: Markers must hold finite numbers")
    labels = _labels(mat["ParameterGroup"], str(path))
    if len(labels) != markers.shape[1]:
        raise HumanEvaError(f"{path}: POINT/LABELS has {len(labels)} labels but Markers has "
                            f"{markers.shape[1]} points")
    markers = markers.astype(np.float64) / 1000.0
    markers.setflags(write=False)
    return Mocap(markers, labels, path)


def is_missing(points: np.ndarray) -> np.ndarray:
    """(..., 3) -> (...,): the point is (0, 0, 0)."""
    return np.all(points == 0.0, axis=-1)
