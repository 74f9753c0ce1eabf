"""Readers and writers of camera calibration files.

Every reader returns :class:`~eetrack.geometry.cameras.Camera` objects in eetrack's convention
(``x_cam = R @ X_world + t``, metres, OpenCV distortion, see :mod:`eetrack.geometry.cameras`).

Formats
-------
anipose / Pose2Sim TOML (``.toml``)
    One table per camera with keys ``name``, ``size = [width, height]``, ``matrix`` (3x3),
    ``distortions = [k1, k2, p1, p2]`` (or 5 values with ``k3``), ``rotation`` (Rodrigues vector,
    world -> camera), ``translation`` (metres, world -> camera) and ``fisheye = false``. Tables
    that carry none of these keys (Pose2Sim's ``[metadata]``) are ignored.
HumanEva ``.cal``
    22 whitespace-separated numbers: ``fx fy cx cy skew k1 k2 p1 p2 k3``, the rotation row-major
    (9) and the translation in millimetres (3); ``K[0, 1] = fx * skew`` (Bouguet toolbox).
Qualisys ``.qca.txt`` (XML export of QTM)
    Per camera: the camera-to-world rotation ``M`` and centre ``C`` (mm) of ``<transform>``, the
    intrinsics in sensor sub-pixels (1/64 pixel). Conversion as Pose2Sim does it:
    ``R = Rx(pi) @ M``, ``t = -R @ C / 1000``, ``f = focalLength / 64``,
    ``c = centerPoint / 64 - fov_video offset``; the distortion coefficients are used as written.
"""

from __future__ import annotations

import hashlib
import tomllib
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from eetrack.geometry.cameras import Camera
from eetrack.io.safe_write import write_text
from eetrack.io.tomlfile import format_toml

__all__ = [
    "WRITE_FORMATS",
    "CalibrationError",
    "calibration_format",
    "read_calibration",
    "read_calibration_toml",
    "read_humaneva_cal",
    "read_qualisys_qca",
    "write_calibration_toml",
    "write_pose2sim_toml",
]

_CAMERA_KEYS = ("name", "size", "matrix", "distortions", "rotation", "translation", "fisheye")
_REQUIRED_KEYS = ("size", "matrix", "distortions", "rotation", "translation")


class CalibrationError(ValueError):
    """A calibration file that cannot be read; the message names the file and the problem."""


def _numbers(value, shapes: tuple[tuple[int, ...], ...], what: str, where: str) -> np.ndarray:
    """``value`` as a finite float array of one of ``shapes``, or a CalibrationError."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(
            f"{where}: {what} must be numbers of shape {shapes[0]}, got {value!r}") from None
    if arr.shape not in shapes:
        wanted = " or ".join(str(s) for s in shapes)
        raise CalibrationError(f"{where}: {what} must have shape {wanted}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{where}: {what} contains non-finite values: {arr.tolist()}")
    return arr


def _image_size(value, where: str) -> tuple[int, int]:
    size = _numbers(value, ((2,),), "size [width, height]", where)
    if np.any(size <= 0) or np.any(np.abs(size - np.round(size)) > 1e-6):
        raise CalibrationError(f"{where}: size must be two positive integers, got {size.tolist()}")
    w, h = np.round(size).astype(int).tolist()
    return w, h


def _intrinsics(value, where: str) -> np.ndarray:
    K = _numbers(value, ((3, 3),), "matrix", where)
    if K[1, 0] != 0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        raise CalibrationError(
            f"{where}: matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(f"{where}: focal lengths must be positive, got {K.tolist()}")
    return K


def _rotation(M: np.ndarray, where: str) -> np.ndarray:
    """The rotation nearest to an almost orthonormal ``M`` (files round to a few digits)."""
    if np.abs(M @ M.T - np.eye(3)).max() > 1e-3 or np.linalg.det(M) <= 0:
        raise CalibrationError(f"{where}: rotation is not a rotation matrix: {M.tolist()}")
    U, _, Vt = np.linalg.svd(M)
    return U @ Vt


def _camera_from_table(table: Mapping, where: str, default_name: str) -> Camera:
    missing = [k for k in _REQUIRED_KEYS if k not in table]
    if missing:
        raise CalibrationError(f"{where}: missing key(s) {', '.join(missing)}")
    if unknown := sorted(k for k in table if k not in _CAMERA_KEYS):  # fishye: no default kept
        warnings.warn(f"{where}: unknown key(s) {unknown} ignored (known: "
                      f"{', '.join(_CAMERA_KEYS)})", stacklevel=3)
    if table.get("fisheye", False):
        raise CalibrationError(f"{where}: fisheye = true is not supported (pinhole cameras only)")
    name = table.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise CalibrationError(f"{where}: name must be a non-empty string, got {name!r}")
    return Camera.from_rvec(
        name=name,
        size=_image_size(table["size"], where),
        K=_intrinsics(table["matrix"], where),
        dist=_numbers(table["distortions"], ((4,), (5,)), "distortions", where),
        rvec=_numbers(table["rotation"], ((3,),), "rotation (Rodrigues vector)", where),
        t=_numbers(table["translation"], ((3,),), "translation", where),
    )


def _check_unique_names(cameras: Sequence[Camera], where: str) -> None:
    names = [c.name for c in cameras]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise CalibrationError(f"{where}: duplicate camera names {duplicates}")


def read_calibration_toml(path) -> list[Camera]:
    """Read an anipose / Pose2Sim calibration TOML file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of Camera
        In file order; a camera's name is its ``name`` key (else its table name).

    Raises
    ------
    CalibrationError
        Invalid TOML, no camera table, a missing key, a wrong shape, a non-finite number,
        ``fisheye = true`` or duplicate names; the message names the file and the camera.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise CalibrationError(f"{path}: not a valid TOML file: {err}") from None
    cameras = [
        _camera_from_table(table, f"{path}: camera [{key}]", key)
        for key, table in data.items()
        if isinstance(table, dict) and any(k in table for k in _CAMERA_KEYS)
    ]
    if not cameras:
        raise CalibrationError(f"{path}: no camera table (a table with a 'matrix' key)")
    _check_unique_names(cameras, str(path))
    return cameras


def _significant(values: np.ndarray, digits: int = 12) -> list:
    """Numbers rounded to ``digits`` significant digits (nested lists).

    A calibration computed on two CPUs can differ in the last bit (BLAS and SIMD maths sum in
    different orders); written to 12 digits (sub-nanometre, sub-nanoradian) the files are the
    same, and so is every run that reads them (issue #15).
    """
    return np.vectorize(lambda v: float(f"{v:.{digits}g}"))(np.asarray(values, float)).tolist()


def write_calibration_toml(path, cameras: Sequence[Camera], metadata: Mapping | None = None
                           ) -> None:
    """Write cameras to eetrack's ``calibration.toml`` (anipose / Pose2Sim TOML), atomically.

    Parameters
    ----------
    path : str or Path
    cameras : sequence of Camera
        Written as tables named after the cameras, with 5 distortion coefficients.
    metadata : mapping, optional
        Written as a ``[metadata]`` table after the cameras (how the calibration was made, its
        world frame, its errors); readers ignore it. Its keys must not be camera keys.
    """
    path = Path(path)
    if not cameras:
        raise CalibrationError(f"{path}: no cameras to write")
    _check_unique_names(cameras, str(path))
    tables = {
        cam.name: {
            "name": cam.name,
            "size": list(cam.size),
            "matrix": _significant(cam.K),
            "distortions": _significant(cam.dist),
            "rotation": _significant(cam.rvec),
            "translation": _significant(cam.t),
            "fisheye": False,
        }
        for cam in cameras
    }
    if metadata:
        clash = sorted(set(metadata) & set(_CAMERA_KEYS))
        if clash or "metadata" in tables:
            raise CalibrationError(f"{path}: metadata keys {clash} or a camera named metadata "
                                   "would be read as a camera")
        tables["metadata"] = dict(metadata)
    write_text(path, format_toml(tables))


def write_pose2sim_toml(path, cameras: Sequence[Camera], error_px: float = 0.0) -> None:
    """Write cameras as Pose2Sim writes its ``Calib_*.toml``, atomically.

    Pose2Sim's layout: a table per camera with ``name``, ``size`` (floats), ``matrix``, four
    ``distortions`` ``[k1, k2, p1, p2]``, ``rotation``, ``translation`` (metres) and
    ``fisheye = false``, then ``[metadata]`` with ``adjusted = false`` and ``error`` (its
    reprojection error, pixels).

    Raises
    ------
    CalibrationError
        No cameras, duplicate names, a skewed matrix or ``k3 != 0`` (Pose2Sim keeps neither).
    """
    path = Path(path)
    if not cameras:
        raise CalibrationError(f"{path}: no cameras to write")
    _check_unique_names(cameras, str(path))
    tables = {}
    for cam in cameras:
        if cam.dist[4] != 0.0 or cam.K[0, 1] != 0.0:
            raise CalibrationError(f"{path}: camera {cam.name} has k3 = {cam.dist[4]:g} and "
                                   f"skew {cam.K[0, 1]:g}; Pose2Sim's TOML holds neither "
                                   "(write eetrack's format instead)")
        tables[cam.name] = {"name": cam.name, "size": [float(v) for v in cam.size],
                            "matrix": _significant(cam.K),
                            "distortions": _significant(cam.dist[:4]),
                            "rotation": _significant(cam.rvec),
                            "translation": _significant(cam.t), "fisheye": False}
    tables["metadata"] = {"adjusted": False, "error": float(error_px)}
    write_text(path, format_toml(tables))


#: the calibration file formats eetrack writes
WRITE_FORMATS = ("eetrack", "pose2sim")


def calibration_format(path, given: str | None = None) -> str:
    """The format to write ``path`` in: ``given``, else by name.

    ``Calib*.toml`` (Pose2Sim's names) is ``pose2sim``, any other ``*.toml`` ``eetrack``.

    Raises
    ------
    CalibrationError
        An unknown format, or a name that is not ``.toml`` without a format.
    """
    path = Path(path)
    if given is not None:
        if given not in WRITE_FORMATS:
            raise CalibrationError(f"unknown calibration format {given!r} (known: "
                                   f"{', '.join(WRITE_FORMATS)})")
        return given
    if path.suffix.lower() != ".toml":
        raise CalibrationError(f"{path}: calibrations are written as .toml (eetrack's "
                               "calibration.toml or Pose2Sim's Calib_*.toml)")
    return "pose2sim" if path.name.lower().startswith("calib_") else "eetrack"


# ---------------------------------------------------------------------------------- HumanEva
def read_humaneva_cal(path, name: str | None = None, size: tuple[int, int] = (640, 480)) -> Camera:
    """Read a HumanEva ``.cal`` camera calibration (Bouguet toolbox parameters).

    Parameters
    ----------
    path : str or Path
    name : str, optional
        Camera name; defaults to the file stem (``C1`` for ``C1.cal``).
    size : tuple of int
        Image ``(width, height)``; the file does not store it (HumanEva-I: 640x480).

    Returns
    -------
    Camera
        Translation converted from millimetres to metres, ``K[0, 1] = fx * skew``.
    """
    path = Path(path)
    tokens = path.read_text(encoding="utf-8").split()
    try:
        values = np.array([float(v) for v in tokens])
    except ValueError as err:
        raise CalibrationError(f"{path}: HumanEva .cal must hold only numbers: {err}") from None
    if values.shape != (22,):
        raise CalibrationError(
            f"{path}: HumanEva .cal must hold 22 numbers (fc 2, cc 2, skew 1, kc 5, R 9, T 3), "
            f"got {values.size}")
    if not np.all(np.isfinite(values)):
        raise CalibrationError(f"{path}: non-finite numbers: {values.tolist()}")
    fx, fy, cx, cy, skew = values[:5]
    K = np.array([[fx, skew * fx, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return Camera(
        name=path.stem if name is None else name,
        size=size,
        K=_intrinsics(K, str(path)),
        dist=values[5:10],
        R=_rotation(values[10:19].reshape(3, 3), str(path)),
        t=values[19:22] / 1000.0,
    )


# ---------------------------------------------------------------------------------- Qualisys
def _attributes(element: ET.Element | None, keys: tuple[str, ...], where: str) -> np.ndarray:
    if element is None:
        raise CalibrationError(f"{where}: missing element")
    try:
        return np.array([float(element.attrib[k]) for k in keys])
    except KeyError as err:
        raise CalibrationError(f"{where}: <{element.tag}> lacks attribute {err}") from None
    except ValueError as err:
        raise CalibrationError(f"{where}: <{element.tag}> has a non-numeric value: {err}") from None


def _qualisys_camera(element: ET.Element, where: str) -> Camera:
    if element.attrib.get("viewrotation", "0") != "0":
        raise CalibrationError(f"{where}: viewrotation != 0 is not supported")
    box = ("left", "top", "right", "bottom")
    fov = _attributes(element.find("fov_video"), box, f"{where} <fov_video>")
    fov_max = _attributes(element.find("fov_video_max"), box, f"{where} <fov_video_max>")
    marker_max = _attributes(element.find("fov_marker_max"), box, f"{where} <fov_marker_max>")
    if not np.array_equal(fov_max, marker_max):
        raise CalibrationError(
            f"{where}: video and marker resolutions differ (fov_video_max {fov_max.tolist()}, "
            f"fov_marker_max {marker_max.tolist()}): not supported")
    rows = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
    transform = _attributes(element.find("transform"), (*rows, "x", "y", "z"),
                            f"{where} <transform>")
    intrinsic = _attributes(
        element.find("intrinsic"),
        ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV", "radialDistortion1",
         "radialDistortion2", "tangentalDistortion1", "tangentalDistortion2",
         "radialDistortion3"),
        f"{where} <intrinsic>")
    if not (np.all(np.isfinite(transform)) and np.all(np.isfinite(intrinsic))):
        raise CalibrationError(f"{where}: non-finite calibration values")
    fu, fv, cu, cv = intrinsic[:4] / 64.0
    left, top, right, bottom = fov
    K = np.array([[fu, 0.0, cu - left], [0.0, fv, cv - top], [0.0, 0.0, 1.0]])
    R = np.diag([1.0, -1.0, -1.0]) @ _rotation(transform[:9].reshape(3, 3), where)  # Rx(pi) @ M
    centre = transform[9:] / 1000.0
    k1, k2, p1, p2, k3 = intrinsic[4:]
    return Camera(
        name=element.attrib.get("serial", where),
        size=(int(right - left + 1), int(bottom - top + 1)),
        K=_intrinsics(K, where),
        dist=np.array([k1, k2, p1, p2, k3]),
        R=R,
        t=-R @ centre,
    )


def read_qualisys_qca(path) -> list[Camera]:
    """Read a Qualisys QTM calibration export (``.qca.txt``, XML).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of Camera
        In file order, named by their ``serial`` attribute.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise CalibrationError(f"{path}: not a valid Qualisys XML file: {err}") from None
    elements = root.findall("./cameras/camera")
    if not elements:
        raise CalibrationError(f"{path}: no <cameras><camera> elements")
    cameras = [_qualisys_camera(el, f"{path}: camera {i} ({el.attrib.get('serial', '?')})")
               for i, el in enumerate(elements)]
    _check_unique_names(cameras, str(path))
    return cameras


# ---------------------------------------------------------------------------------- dispatch
def read_calibration(path) -> list[Camera]:
    """Read any supported calibration file, chosen by its name.

    ``*.toml``: anipose / Pose2Sim; ``*.cal``: HumanEva (one camera); ``*.qca``, ``*.qca.txt`` or
    another ``*.txt`` / ``*.xml`` file that holds XML: Qualisys.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of Camera
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return read_calibration_toml(path)
    if suffix == ".cal":
        return [read_humaneva_cal(path)]
    if suffix == ".qca" or (suffix in (".txt", ".xml")
                            and path.read_text(encoding="utf-8").lstrip().startswith("<")):
        return read_qualisys_qca(path)
    raise CalibrationError(
        f"{path}: unknown calibration format (expected .toml, .cal or Qualisys .qca.txt)")


def calibration_digest(sequence: Path) -> str | None:
    """The SHA-256 of a sequence's ``calibration.toml`` (recorded in ``report.json``), or None."""
    path = Path(sequence) / "calibration.toml"
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
