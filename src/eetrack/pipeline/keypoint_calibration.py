"""Calibrating a sequence's cameras from the person: what ``eetrack calibrate keypoints`` does.

:func:`calibrate_sequence` reads the intrinsics (``--intrinsics``, or those of the sequence's own
``calibration.toml``), the frames of ``images/`` or ``videos/`` (one per camera of the
intrinsics) and the keypoints as ``eetrack track`` takes them (given, the sequence's
``keypoints2d.npz``, or detected and saved into it), calibrates the extrinsics
(:func:`eetrack.calibration.from_keypoints.calibrate_from_keypoints`) and writes
``calibration.toml`` (metres, Z up: the sequence's ``sequence.toml`` must keep the default
``units = "m"`` and ``up_axis = "z"``).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from eetrack.calibration.from_keypoints import KeypointCalibration, calibrate_from_keypoints
from eetrack.calibration.sync import warn_if_short
from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import read_calibration, write_calibration_toml
from eetrack.io.frame_sources import frame_sources
from eetrack.io.keypoints import (
    KEYPOINTS_FILE,
    load_keypoints,
    partial_detection,
    read_openpose_folder,
)
from eetrack.io.safe_write import check_not_input, check_target
from eetrack.io.sequence import SequenceFolder
from eetrack.observation.keypoints.detectors import detect_and_save
from eetrack.pipeline.run import check_detected

__all__ = ["MIN_SHARED_S", "calibrate_sequence"]

#: below this much time of the person seen by two cameras or more, seconds, a warning: on the
#: BlazePose renders of docs/calibration.md, the worst camera of a 1.3 s walk was 41-249 mm off,
#: of a 4 s walk 13-54 mm, of an 8 s walk at most 17 mm
MIN_SHARED_S = 8.0


def _settings(path: Path) -> dict:
    """``sequence.toml`` (or nothing), refused where it is not in metres with Z up."""
    file = path / "sequence.toml"
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8")) if file.is_file() else {}
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{file}: not a valid TOML file: {err}") from None
    if data.get("units", "m") != "m" or data.get("up_axis", "z") != "z":
        raise ValueError(f"{file}: units and up_axis must be \"m\" and \"z\" for a calibration "
                         "made from keypoints (it is written in metres, Z up)")
    return data


def _intrinsics(path: Path, intrinsics: str | Path | None) -> list[Camera]:
    source = Path(intrinsics) if intrinsics is not None else path / "calibration.toml"
    if not source.is_file():
        raise ValueError(f"{path}: no calibration.toml to take the intrinsics from; give "
                         "--intrinsics FILE (a calibration file of the cameras, e.g. from "
                         "`eetrack calibrate board`)")
    return read_calibration(source)


def _keypoints(path: Path, cameras: list[Camera], keypoints, progress: bool):
    """The keypoints, in pixels of ``cameras``: given, the sequence's own, or detected."""
    sources = frame_sources(path, cameras)
    counts = {c.name: s.n_frames for c, s in zip(cameras, sources, strict=True)}
    if len(set(counts.values())) > 1:
        raise ValueError(f"{path}: frame counts differ between cameras: {counts} (cut the "
                         "videos to the same instants first: eetrack sync)")
    given = Path(keypoints) if keypoints is not None else path / KEYPOINTS_FILE
    names = [c.name for c in cameras]
    # a detection of some frames (a track --frames run's) is completed below
    partial = keypoints is None and partial_detection(given)
    check_detected(keypoints, range(sources[0].n_frames))
    if (keypoints is not None or given.exists()) and not partial:
        found = (read_openpose_folder(given, names) if given.is_dir()
                 else load_keypoints(given))
        if list(found.camera_names) != names or found.n_frames != sources[0].n_frames:
            raise ValueError(f"{given}: keypoints of cameras {list(found.camera_names)} and "
                             f"{found.n_frames} frames, but the frames are of {names} and "
                             f"{sources[0].n_frames} frames")
        return found
    # the detector needs frames and cameras only: the extrinsics are not used yet
    with SequenceFolder(path, cameras, sources, 60.0, None, {}, np.eye(4)) as seq:
        return detect_and_save(seq, progress=progress)


def calibrate_sequence(sequence: str | Path, out: str | Path,
                       intrinsics: str | Path | None = None, stature_m: float | None = None,
                       keypoints: str | Path | None = None, overwrite: bool = False,
                       progress: bool = True) -> KeypointCalibration:
    """Calibrate a sequence's cameras from the person's keypoints and write ``out``.

    Parameters
    ----------
    sequence : str or Path
        A sequence folder, with or without a ``calibration.toml``.
    out : str or Path
        The calibration to write (``SEQ/calibration.toml`` makes the sequence trackable).
    intrinsics : str or Path, optional
        A calibration file (any format :func:`eetrack.io.calibration.read_calibration` reads)
        whose cameras' intrinsics are used; default the sequence's ``calibration.toml``.
    stature_m : float, optional
        The subject's height, metres (default ``sequence.toml [body] stature_m``).
    keypoints : str or Path, optional
        A ``keypoints2d.npz`` or an OpenPose/Pose2Sim JSON folder.
    overwrite : bool
        Replace an existing ``out``.
    progress : bool

    Returns
    -------
    KeypointCalibration

    Raises
    ------
    ValueError
        In one line naming the file or option, or the camera that cannot be calibrated.
    """
    path, out = Path(sequence), Path(out)
    if not path.is_dir():
        raise ValueError(f"{path}: not a sequence folder (no such directory)")
    check_target(out)
    check_not_input(out, [Path(p) for p in (keypoints, intrinsics) if p])
    if out.exists() and not overwrite:
        raise ValueError(f"{out}: exists; pass --overwrite to replace it")
    settings = _settings(path)
    stature_m = stature_m or settings.get("body", {}).get("stature_m")
    if not stature_m:
        raise ValueError(f"{path}: the metric scale needs the subject's height: give --stature "
                         "M (or [body] stature_m in sequence.toml)")
    cameras = _intrinsics(path, intrinsics)
    found = _keypoints(path, cameras, keypoints, progress)
    result = calibrate_from_keypoints(found, cameras, float(stature_m))
    warn_if_short(found, float(settings.get("fps", 60.0)), MIN_SHARED_S,  # toml's default fps
                  "from 4 s walks the worst camera came out up to 5 cm off, from 1.3 s walks "
                  "up to 25 cm (docs/calibration.md)",
                  f"record at least {MIN_SHARED_S:g} s of walking around the capture volume")
    write_calibration_toml(out, result.cameras)
    return result
