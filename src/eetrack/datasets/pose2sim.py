"""A Pose2Sim project folder as an eetrack sequence folder (``eetrack import pose2sim``).

A Pose2Sim trial folder holds::

    calibration/   Calib*.toml (Pose2Sim/anipose) or a Qualisys *.qca.txt export
    videos/        one video per camera
    pose/          optional: <camera>_json/ folders of OpenPose-style JSON per frame
    pose-3d/       optional: Pose2Sim's own triangulated result, *.trc (Y up)

How cameras are matched (Pose2Sim's own rule: everything sorted by name): the calibration's
cameras, sorted by name, are paired in order with the videos sorted by file name, and the i-th
camera takes the i-th video's name (``videos/cam01.mp4`` -> camera ``cam01``); the JSON folders are
matched to those names (:func:`eetrack.io.keypoints.read_openpose_folder`). A project whose
calibration has a different number of cameras than it has videos is refused.

The 3D result is a markerless estimate, not motion capture: it is copied into the sequence's
``reference/`` folder and becomes ``groundtruth.npz`` only when asked (``as_groundtruth``; the
filtered file, Pose2Sim's final result, where there are several), as the 15 joints of its
keypoints (the same mapping as the 2D keypoints, :mod:`eetrack.io.keypoint_layouts`). Pose2Sim
writes TRC files with OpenSim's Y-up axes, ``(X, Y, Z)_trc = (y, z, x)_world``; they are turned
back to the calibration's Z-up world.

Links. A project may be made of symbolic links (to videos kept elsewhere). A video in
``videos/`` or a result in ``pose-3d/`` that is a link is copied only when it leads to a regular
file, checked on the opened file (:func:`eetrack.io.safe_write.copy_file`): the copy is the
content the user can read there, written as a regular file inside the new sequence folder, never
through a link. A link to anything else (a device such as ``/dev/zero``, a pipe, a folder, a
dangling link) is refused by a line naming it, so a planted link cannot make the import read
endlessly, hang, or copy a folder. With ``link=True`` (``--link``) the sequence's videos are
links to the resolved targets, which must be regular files too. The sequence folder is written
under a temporary name of its own (:func:`eetrack.io.owned_folder.replacing_folder`) and moved
into place when complete; nothing else beside ``out`` is touched (no ``.partial`` of another's
is deleted).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import cv2
import numpy as np

from eetrack.geometry.body import JOINT_NAMES
from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import read_calibration, write_calibration_toml
from eetrack.io.frame_sources import VIDEO_SUFFIXES, natural_key
from eetrack.io.keypoint_layouts import JOINT_SOURCES
from eetrack.io.keypoints import KEYPOINTS_FILE, read_openpose_folder, save_keypoints
from eetrack.io.owned_folder import replacing_folder
from eetrack.io.plausibility import STATURE_RANGE_M
from eetrack.io.safe_write import WriteError, copy_file
from eetrack.io.tomlfile import format_toml
from eetrack.io.trc import read_trc

__all__ = ["Pose2SimError", "import_pose2sim", "joints_from_trc"]


class Pose2SimError(ValueError):
    """A Pose2Sim project that cannot be imported; the message names the file or folder."""


def _calibration(project: Path, calibration: Path | None):
    if calibration is None:
        folder = project / "calibration"
        found = sorted([*folder.glob("*.toml"), *folder.glob("*.qca.txt")])
        if len(found) != 1:
            raise Pose2SimError(f"{folder}: expected one Calib*.toml or *.qca.txt, found "
                                f"{[p.name for p in found] or 'none'}; pass --calibration FILE")
        calibration = found[0]
    if not calibration.is_file() and (project / "calibration" / calibration).is_file():
        calibration = project / "calibration" / calibration  # a name the listing above gave
    if not calibration.is_file():
        raise Pose2SimError(f"{calibration}: no such calibration file")
    return calibration, read_calibration(calibration)


def joints_from_trc(path, layout: str = "body_25b") -> tuple[np.ndarray, float]:
    """The 15 joints of a Pose2Sim TRC file, in the Z-up world of its calibration.

    Parameters
    ----------
    path : str or Path
    layout : str
        The keypoint layout whose names the markers carry (Pose2Sim: the 2D model's).

    Returns
    -------
    joints : ndarray of shape (T, 15, 3)
        Metres; NaN where a marker is missing or a joint has no marker (e.g. no head top).
    rate : float
        The file's DataRate, frames per second.
    """
    names, _, points, header = read_trc(path)  # points (T, N, 3), metres
    world = points[..., [2, 0, 1]]  # (X, Y, Z)_trc = (y, z, x)_world
    index = {name: i for i, name in enumerate(names)}
    out = np.full((world.shape[0], len(JOINT_NAMES), 3), np.nan)
    for j, joint in enumerate(JOINT_NAMES):
        sources = JOINT_SOURCES[layout][joint]
        if sources and all(s in index for s in sources):
            out[:, j] = world[:, [index[s] for s in sources]].mean(axis=1)
    return out, float(header.get("DataRate", 60.0))


def import_pose2sim(project, out, calibration=None, as_groundtruth: bool = False,
                    link: bool = False, image_scale: float = 1.0, stature_m: float | None = None,
                    fps: float | None = None) -> Path:
    """Write a sequence folder from a Pose2Sim project (module docstring).

    The folder is written beside ``out`` under a temporary name and moved into place when it is
    complete, so a failed import leaves nothing that looks like a sequence.

    Parameters
    ----------
    project : str or Path
        The trial folder (``calibration/``, ``videos/``, optional ``pose/``, ``pose-3d/``).
    out : str or Path
        The sequence folder to create (must not exist, or be empty).
    calibration : str or Path, optional
        The calibration file, when ``calibration/`` holds several.
    as_groundtruth : bool
        Also write Pose2Sim's 3D result as ``groundtruth.npz`` (it is not motion capture).
    link : bool
        Symlink the videos instead of copying them.
    image_scale : float
        ``sequence.toml image_scale`` (0.5 tracks 1080p video at half resolution).
    stature_m : float, optional
        ``[body] stature_m`` of the subject (scales the cone radii), metres.
    fps : float, optional
        Frame rate; default the videos' own, which must agree (:func:`_common_rate`).

    Returns
    -------
    Path
    """
    project, out = Path(project), Path(out)
    if not project.is_dir():
        raise Pose2SimError(f"{project}: no such project folder")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise Pose2SimError(f"{out}: exists and is not an empty folder (an earlier import?): "
                            "choose another --out, or remove that folder yourself")
    lo, hi = STATURE_RANGE_M
    if stature_m is not None and not lo <= stature_m <= hi:
        raise Pose2SimError(f"--stature is the subject's height in metres, in [{lo}, {hi}]; got "
                            f"{stature_m:g}")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise Pose2SimError(f"--fps must be a positive frame rate, got {fps}")
    calib_path, cameras = _calibration(project, None if calibration is None else
                                       Path(calibration))
    videos = sorted((p for p in (project / "videos").glob("*")
                     if p.suffix.lower() in VIDEO_SUFFIXES), key=natural_key)
    odd = [p for p in videos if not p.resolve().is_file()]
    if odd:
        raise Pose2SimError(f"{odd[0]}: not a regular file (or a link to one); eetrack reads and "
                            "copies only regular video files")
    if len(videos) != len(cameras):
        raise Pose2SimError(f"{project / 'videos'}: {len(videos)} videos for the "
                            f"{len(cameras)} cameras of {calib_path}")
    cameras = sorted(cameras, key=lambda c: natural_key(Path(c.name)))
    cameras = [Camera(v.stem, c.size, c.K, c.dist, c.R, c.t) for c, v in
               zip(cameras, videos, strict=True)]
    containers = _containers(videos)
    fps = _common_rate(containers, project / "videos") if fps is None else float(fps)
    reported = {name: n for name, (_, n) in containers.items()}
    with replacing_folder(out, None, inputs=[project], kind="sequence") as work:
        _write_sequence(project, work, cameras, videos, reported, fps, as_groundtruth,
                        link, image_scale, stature_m)
    return out


def _containers(videos: list[Path]) -> dict[str, tuple[float, int]]:
    """Frame rate and frame count that every video's container reports (nothing decoded).

    The count may be inexact (the import only compares it with the keypoints'); a video that
    cannot be opened gives ``(0.0, 0)``.
    """
    info = {}
    for video in videos:
        cap = cv2.VideoCapture(str(video))
        info[video.name] = ((float(cap.get(cv2.CAP_PROP_FPS)),
                             int(cap.get(cv2.CAP_PROP_FRAME_COUNT))) if cap.isOpened()
                            else (0.0, 0))
        cap.release()
    return info


def _common_rate(containers: dict[str, tuple[float, int]], folder: Path) -> float:
    """The videos' frame rate (:func:`_containers`), which must agree within 0.1 %.

    Raises
    ------
    Pose2SimError
        When a video gives none, or they disagree (the message asks for ``--fps``).
    """
    rates = {name: rate for name, (rate, _) in containers.items()}
    bad = [name for name, rate in rates.items() if not (math.isfinite(rate) and rate > 0)]
    if bad:
        raise Pose2SimError(f"{folder}: no frame rate can be read from {bad}; pass --fps")
    low, high = min(rates.values()), max(rates.values())
    if high > low * 1.001:
        raise Pose2SimError(f"{folder}: the videos' frame rates differ ({rates}); pass --fps")
    return float(np.median(list(rates.values())))


def _write_sequence(project: Path, out: Path, cameras: list[Camera], videos: list[Path],
                    reported: dict[str, int], fps: float, as_groundtruth: bool, link: bool,
                    image_scale: float, stature_m: float | None) -> None:
    """The files of :func:`import_pose2sim` in the new folder ``out``.

    ``reported`` is every video's frame count as its container gives it (:func:`_containers`).
    """
    (out / "videos").mkdir(parents=True)
    for video in videos:
        target = out / "videos" / video.name
        if link:
            target.symlink_to(video.resolve())
        else:
            try:
                copy_file(video, target)  # the content of a regular file, never a device
            except WriteError as err:
                raise Pose2SimError(str(err)) from None
    write_calibration_toml(out / "calibration.toml", cameras)
    settings: dict = {"fps": fps, "up_axis": "z", "units": "m", "image_scale": image_scale}
    if (project / "pose").is_dir():
        keypoints = read_openpose_folder(project / "pose", [c.name for c in cameras])
        save_keypoints(out / KEYPOINTS_FILE, keypoints)
        if any(n != keypoints.n_frames for n in reported.values()):
            warnings.warn(f"{project / 'pose'}: keypoints of {keypoints.n_frames} frames, but the "
                          f"videos report {reported}; tracking needs one keypoint frame per video "
                          "frame", stacklevel=3)
    results = sorted((project / "pose-3d").glob("*.trc")) if (project / "pose-3d").is_dir() else []
    if results:
        (out / "reference").mkdir()
        for trc in results:
            try:
                copy_file(trc, out / "reference" / trc.name)
            except WriteError as err:
                raise Pose2SimError(str(err)) from None
        final = [r for r in results if "filt" in r.stem] or results  # Pose2Sim's filtered result
        joints, trc_fps = joints_from_trc(final[0])
        if abs(trc_fps - fps) > 0.01 * fps:
            warnings.warn(f"{final[0]}: DataRate {trc_fps:g} but the sequence's frame rate is "
                          f"{fps:g}; the reference is read frame by frame", stacklevel=3)
        if as_groundtruth:
            np.savez(out / "groundtruth.npz", joints=joints,
                     valid=np.isfinite(joints).all(axis=(1, 2)), joint_names=np.array(JOINT_NAMES))
    if stature_m is not None:
        settings["body"] = {"stature_m": float(stature_m)}
    (out / "sequence.toml").write_text(format_toml(settings))
