"""Exports of a tracking output folder: TRC, C3D, BVH and CSV (``eetrack export``).

The tracking output folder (docs/conventions.md, docs/formats.md) holds ``joints.npz``
(joints (T, 15, 3) metres, Z-up world, frames (T,), joint_names, for ``ee`` end_effectors
(T, 4, 2, 3)) and ``report.json``. :func:`load_output` reads and checks it; a folder whose
``report.json`` is not ``"status": "complete"`` (a partial or interrupted run) is refused.

Markers: the 15 joints in docs/conventions.md order, then, where ``joints.npz`` has the limb
filters' end-effectors, ``<limb>_proximal`` and ``<limb>_distal`` for every limb of
:data:`eetrack.geometry.limbs.LIMB_NAMES` (``l_forearm_proximal`` is the left elbow of the left
forearm's filter). One row per frame from the first to the last tracked frame, at the sequence's
frame rate; the time of sequence frame ``t`` is ``t / fps``. Frames: CSV's ``frame`` is the
sequence frame (from 0); TRC's ``Frame#`` counts the file's rows from 1 and its
``OrigDataStartFrame`` is the first row's sequence frame (Pose2Sim's convention); C3D's header
first frame is the sequence frame plus 1 (C3D counts from 1). A joint that was not tracked (NaN)
is a missing value in every format, never a zero:

=======  ==========================================================================  =========
format   axes                                                                        missing
=======  ==========================================================================  =========
TRC      OpenSim / Pose2Sim Y up, ``(X, Y, Z)_trc = (y, z, x)_world``, metres        empty cell
C3D      the Z-up world as is, millimetres (:mod:`eetrack.export.c3d`)                   residual -1
CSV      the Z-up world as is, metres; header ``frame, time_s, pelvis_x, ...``       empty cell
BVH      Y up, ``(X, Y, Z)_bvh = (x, z, -y)_world``, centimetres                     last pose
         (:mod:`eetrack.export.skeleton_bvh`)                                              held
=======  ==========================================================================  =========

The overlay video is :func:`eetrack.export.video.export_video`.
"""

from __future__ import annotations

import csv
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eetrack.export.c3d import write_c3d
from eetrack.export.skeleton_bvh import write_skeleton_bvh
from eetrack.geometry.body import JOINT_NAMES, BodyShape
from eetrack.geometry.limbs import LIMB_NAMES
from eetrack.io.calibration import calibration_digest
from eetrack.io.owned_folder import note_written
from eetrack.io.safe_write import (
    WriteError,
    atomic_path,
    check_not_input,
    check_target,
    read_json,
)
from eetrack.io.sequence import SequenceError, body_shape_for, sequence_frame_rate
from eetrack.io.trc import write_trc
from eetrack.reporting.outputs import read_joints

__all__ = ["DEFAULT_FPS", "FILE_FORMATS", "ExportError", "TrackedOutput",
           "check_replaceable", "check_same_sequence", "export", "export_bvh", "export_c3d",
           "export_csv", "export_trc", "load_output"]

#: frames per second when neither the sequence nor the caller gives a rate
DEFAULT_FPS = 60.0
#: the formats :func:`export` writes, and the file each is written to by default
FILE_FORMATS = {"trc": "joints.trc", "c3d": "joints.c3d", "bvh": "joints.bvh",
                "csv": "joints.csv"}
#: (X, Y, Z)_trc = (y, z, x)_world, as Pose2Sim writes (eetrack.datasets.pose2sim.joints_from_trc)
TRC_FROM_WORLD = [1, 2, 0]


class ExportError(ValueError):
    """An output folder or export target that cannot be used; the message names the file."""


@dataclass(frozen=True, eq=False)
class TrackedOutput:
    """A complete tracking output folder, on a grid of consecutive frames.

    Attributes
    ----------
    path : Path
        The output folder.
    frames : ndarray of shape (T,) int
        Consecutive sequence frame numbers, from the first to the last tracked frame.
    joints : ndarray of shape (T, 15, 3)
        Metres, Z-up world; NaN where a joint (or a whole frame absent from ``joints.npz``) was
        not tracked.
    end_effectors : ndarray of shape (T, 4, 2, 3) or None
        The limb filters' proximal and distal joints of :data:`LIMB_NAMES`, if the run had them.
    fps : float
        Frames per second.
    fps_source : str
        Where ``fps`` came from (the sequence's ``sequence.toml``, the caller, or the default).
    sequence : Path or None
        The sequence folder (the caller's, else ``report.json``'s ``"sequence"``).
    report : dict
        ``report.json``.
    """

    path: Path
    frames: np.ndarray
    joints: np.ndarray
    end_effectors: np.ndarray | None
    fps: float
    fps_source: str
    sequence: Path | None
    report: dict

    @property
    def times(self) -> np.ndarray:
        """Seconds of every frame, ``frames / fps``, shape (T,)."""
        return self.frames / self.fps

    @property
    def marker_names(self) -> list[str]:
        """The M marker names: the joints, then the end-effectors' (module docstring)."""
        ends = [] if self.end_effectors is None else [
            f"{limb}_{end}" for limb in LIMB_NAMES for end in ("proximal", "distal")]
        return [*JOINT_NAMES, *ends]

    @property
    def markers(self) -> np.ndarray:
        """Positions of the markers of :attr:`marker_names`, metres, shape (T, M, 3)."""
        if self.end_effectors is None:
            return self.joints
        T = self.joints.shape[0]
        return np.concatenate([self.joints, self.end_effectors.reshape(T, -1, 3)], axis=1)

    def body(self, sequence=None) -> BodyShape:
        """The run's body: ``report.json``'s lengths and radii, else measured on the joints.

        Parameters
        ----------
        sequence : SequenceFolder, optional
            Its ``sequence.toml [body]`` applies to a measured body
            (:func:`eetrack.io.sequence.body_shape_for`).

        Raises
        ------
        ExportError
            If ``report.json``'s body is malformed, or no frame has all 15 joints to measure.
        """
        lengths, radii = (self.report.get(k) for k in ("body_lengths_m", "body_radii_m"))
        if lengths:
            try:
                return BodyShape(lengths=dict(lengths),
                                 radii={k: tuple(v) for k, v in (radii or {}).items()})
            except (TypeError, ValueError, AttributeError) as err:
                raise ExportError(f"{self.path / 'report.json'}: body: {err}") from None
        finite = np.isfinite(self.joints).all(axis=(1, 2))
        if not finite.any():
            raise ExportError(f"{self.path / 'joints.npz'}: no frame has all 15 joints")
        return body_shape_for(sequence, self.joints[finite])


def _read_report(path: Path) -> dict:
    if not path.is_file():
        raise ExportError(f"{path}: no such file: is {path.parent} an eetrack output folder?")
    report = read_json(path, ExportError)
    if not isinstance(report, dict):
        raise ExportError(f"{path}: not a report (the JSON is not an object)")
    if report.get("status") != "complete":
        raise ExportError(f"{path}: status is {report.get('status')!r}, not 'complete': a partial "
                          "or interrupted run; track the sequence again before exporting")
    return report


def _on_grid(frames: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Rows of ``values`` (T, ...) for frames ``frames[0] .. frames[-1]``, NaN for absent ones."""
    grid = np.full((frames[-1] - frames[0] + 1, *values.shape[1:]), np.nan)
    grid[frames - frames[0]] = values
    return grid


def recorded_sequence(report: dict, output: Path) -> Path:
    """The sequence of an output folder, as ``report.json`` recorded it.

    ``"sequence"``, or where the sequence lay from the output folder when both were moved
    together (``"sequence_from_output"``).
    """
    recorded = Path(report["sequence"])
    beside = report.get("sequence_from_output")
    if not recorded.is_dir() and isinstance(beside, str) and (output / beside).is_dir():
        return output / beside
    return recorded


def _frame_rate(sequence: Path | None, fps: float | None, recorded=None,
                report: Path | None = None) -> tuple[float, str]:
    if fps is not None:
        if not 0 < fps < np.inf:
            raise ExportError(f"--fps must be a positive number of frames per second, got {fps}")
        return float(fps), "--fps"
    if sequence is not None and sequence.is_dir():
        try:
            return sequence_frame_rate(sequence), f"{sequence / 'sequence.toml'}"
        except SequenceError as err:
            raise ExportError(f"{err} (pass --fps to export without the sequence)") from None
    where = "no sequence is known" if sequence is None else f"{sequence} is not reachable"
    if isinstance(recorded, float) and 0 < recorded < np.inf:  # report.json's own "fps"
        return float(recorded), f"{report}, as the run recorded it ({where})"
    return DEFAULT_FPS, f"the default {DEFAULT_FPS:g} ({where}; pass --fps)"


def check_same_sequence(report: dict, where: Path, cameras: list[str] | None,
                        sequence: Path) -> None:
    """Refuse to use an output with a sequence of other cameras or another calibration.

    Parameters
    ----------
    report : dict
        The output's ``report.json`` (read from ``where``).
    where : Path
    cameras : list of str or None
        The camera names of the sequence folder ``sequence`` (None: not checked).
    sequence : Path

    Raises
    ------
    ExportError
        If ``report.json`` records other camera names or another calibration digest than the
        sequence has (``export --sequence``, ``evaluate``).

    Warns
    -----
    UserWarning
        If the sequence folder ``report.json`` records still exists and is another folder: a
        take with the same cameras and calibration.
    """
    recorded = report.get("cameras") if isinstance(report, dict) else None
    if isinstance(recorded, list) and cameras is not None and list(recorded) != list(cameras):
        raise ExportError(f"{where}: was tracked with cameras {recorded}, but {sequence} has "
                          f"{list(cameras)}: another sequence")
    if not isinstance(report, dict):
        return
    digest = report.get("calibration_sha256")
    if digest is not None and digest != calibration_digest(sequence):
        raise ExportError(f"{where}: tracked with another calibration than "
                          f"{Path(sequence) / 'calibration.toml'}: another sequence, or "
                          "recalibrated")
    tracked = report.get("sequence")  # same cameras and calibration: maybe another take
    if (isinstance(tracked, str) and Path(tracked).is_dir() and Path(sequence).is_dir()
            and not Path(tracked).samefile(sequence)):
        warnings.warn(f"{where}: was tracked on {tracked}, not on {sequence} (the same cameras "
                      "and calibration): is it the right sequence?", stacklevel=2)


def load_output(output, sequence=None, fps: float | None = None) -> TrackedOutput:
    """Read and check a complete tracking output folder.

    Parameters
    ----------
    output : str or Path
        The folder ``eetrack track --out`` wrote.
    sequence : str or Path, optional
        The sequence folder; default ``report.json``'s ``"sequence"``.
    fps : float, optional
        Frames per second; default the sequence's (``sequence.toml``), where the sequence is
        reachable, else :data:`DEFAULT_FPS`.

    Returns
    -------
    TrackedOutput

    Raises
    ------
    ExportError
        If ``joints.npz`` or ``report.json`` is missing or malformed, the run is not complete,
        or ``sequence`` is given and is not a folder.
    """
    path = Path(output)
    if not path.is_dir():
        raise ExportError(f"{path}: no such output folder")
    report = _read_report(path / "report.json")
    arrays = read_joints(path / "joints.npz", ExportError)
    if sequence is not None and not Path(sequence).is_dir():  # the user's word, not report's
        raise ExportError(f"--sequence {sequence}: no such sequence folder")
    if sequence is not None:  # its frame rate is used: it must be the tracked sequence
        check_same_sequence(report, path / "report.json", None, Path(sequence))
    if sequence is None and report.get("sequence"):
        sequence = recorded_sequence(report, path)
    sequence = None if sequence is None else Path(sequence)
    rate, source = _frame_rate(sequence, fps, report.get("fps"), path / "report.json")
    frames = arrays["frames"]
    ends = arrays.get("end_effectors")
    return TrackedOutput(path, np.arange(frames[0], frames[-1] + 1), _on_grid(frames,
                         arrays["joints"]), None if ends is None else _on_grid(frames, ends),
                         rate, source, sequence, report)


def _target(tracked: TrackedOutput, fmt: str, path) -> Path:
    target = tracked.path / FILE_FORMATS[fmt] if path is None else Path(path)
    if target.suffix.lower() != f".{fmt}":  # a reader goes by the name
        raise ExportError(f"{target}: a {fmt.upper()} file needs the suffix .{fmt}")
    if not target.parent.is_dir():
        raise ExportError(f"{target}: no such folder {target.parent}")
    if target.is_dir():
        raise ExportError(f"{target}: is a folder, not a file")
    return check_target(target)  # no link written through, a name that fits


def export_trc(tracked: TrackedOutput, path=None) -> Path:
    """Write the markers as a TRC file (Pose2Sim/OpenSim, Y up, metres; module docstring).

    Parameters
    ----------
    tracked : TrackedOutput
    path : str or Path, optional
        Default ``joints.trc`` in the output folder.

    Returns
    -------
    Path
    """
    target = _target(tracked, "trc", path)
    write_trc(target, tracked.marker_names, tracked.times, tracked.markers[..., TRC_FROM_WORLD],
              units="m", rate_hz=tracked.fps, start_frame=int(tracked.frames[0]))
    return target


def export_csv(tracked: TrackedOutput, path=None) -> Path:
    """Write the markers as CSV: ``frame, time_s, <marker>_x, _y, _z ...`` (metres, Z up).

    Parameters
    ----------
    tracked : TrackedOutput
    path : str or Path, optional
        Default ``joints.csv`` in the output folder.

    Returns
    -------
    Path
    """
    target = _target(tracked, "csv", path)
    header = ["frame", "time_s"] + [f"{m}_{a}" for m in tracked.marker_names for a in "xyz"]
    T = tracked.frames.size
    with atomic_path(target) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for frame, time, row in zip(tracked.frames.tolist(), tracked.times.tolist(),
                                    tracked.markers.reshape(T, -1).tolist(), strict=True):
            writer.writerow([frame, repr(time)] + ["" if np.isnan(v) else repr(v) for v in row])
    return target


def export_c3d(tracked: TrackedOutput, path=None) -> Path:
    """Write the markers as a C3D file (Z-up world, millimetres; :mod:`eetrack.export.c3d`).

    Parameters
    ----------
    tracked : TrackedOutput
    path : str or Path, optional
        Default ``joints.c3d`` in the output folder.

    Returns
    -------
    Path
    """
    target = _target(tracked, "c3d", path)
    write_c3d(target, tracked.marker_names, tracked.markers, tracked.fps,
              first_frame=int(tracked.frames[0]) + 1)
    return target


def export_bvh(tracked: TrackedOutput, path=None) -> tuple[Path, float]:
    """Write the tracked skeleton as BVH (:mod:`eetrack.export.skeleton_bvh`).

    Parameters
    ----------
    tracked : TrackedOutput
    path : str or Path, optional
        Default ``joints.bvh`` in the output folder.

    Returns
    -------
    path : Path
    max_error_m : float
        The largest distance between a joint of the file's forward kinematics and the tracked
        joint, over the tracked frames (non-zero where the tracked bones change length).
    """
    target = _target(tracked, "bvh", path)
    return target, write_skeleton_bvh(target, tracked.joints, tracked.fps,
                                      tracked.body().lengths)


def check_replaceable(target: Path, tracked: TrackedOutput, overwrite: bool) -> None:
    """Refuse to replace an existing file of the user's without ``overwrite``.

    A file inside the output folder itself (eetrack's own, e.g. the default ``joints.trc``) is
    replaced freely; anywhere else an existing file is the user's until they say otherwise; the
    sequence folder (an input) is never written.

    Raises
    ------
    ExportError
        If ``target`` exists outside the output folder and ``overwrite`` is not set, or lies in
        the sequence folder.
    """
    inside = Path(os.path.realpath(target.parent)) == Path(os.path.realpath(tracked.path))
    if not inside:
        try:
            check_not_input(target, [tracked.sequence])
        except WriteError as err:
            raise ExportError(str(err)) from None
    if os.path.lexists(target) and not inside and not overwrite:
        raise ExportError(f"{target}: exists; pass --overwrite to replace it, or choose another "
                          "--out")


def export(output, fmt: str, path=None, sequence=None, fps: float | None = None,
           overwrite: bool = True) -> dict:
    """Export an output folder to one of :data:`FILE_FORMATS` (module docstring).

    Parameters
    ----------
    output : str or Path
        The tracking output folder.
    fmt : {"trc", "c3d", "bvh", "csv"}
    path : str or Path, optional
        The file to write; default ``FILE_FORMATS[fmt]`` in the output folder.
    sequence : str or Path, optional
        The sequence folder giving the frame rate; default ``report.json``'s.
    fps : float, optional
        Frames per second, overriding the sequence's.
    overwrite : bool
        Replace an existing ``path`` outside the output folder (:func:`check_replaceable`;
        ``eetrack export`` passes its ``--overwrite``).

    Returns
    -------
    dict
        ``path``, ``frames`` (rows written), ``fps``, ``fps_source`` and, for BVH,
        ``max_error_mm`` (:func:`export_bvh`).
    """
    if fmt not in FILE_FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; choose one of "
                          f"{', '.join(FILE_FORMATS)} (or video)")
    tracked = load_output(output, sequence, fps)
    check_replaceable(_target(tracked, fmt, path), tracked, overwrite)
    summary = {"frames": int(tracked.frames.size), "fps": tracked.fps,
               "fps_source": tracked.fps_source}
    if fmt == "bvh":
        target, error_m = export_bvh(tracked, path)
        summary["max_error_mm"] = 1000.0 * error_m
    else:
        target = {"trc": export_trc, "c3d": export_c3d, "csv": export_csv}[fmt](tracked, path)
    note_written(target)  # eetrack's own, where it lies in the output folder
    return {"path": target, **summary}
