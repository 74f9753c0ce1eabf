"""The overlay video of a tracking output folder (``eetrack export OUT --format video``).

One video frame per frame of the output (:func:`eetrack.export.exports.load_output`: from the first
to the last tracked frame): every camera's image of the sequence, tiled
(:func:`eetrack.reporting.overlays.tile_images`), with the estimated cone model
(:func:`eetrack.reporting.overlays.draw_cones`, the part colours' legend in the first view), the
tracked joints as a white skeleton and, optionally, the ground truth as a green one under it
(:func:`eetrack.reporting.overlays.draw_skeleton`). A frame that was not tracked shows the images
and "not tracked". A tile the cameras leave empty (3 cameras in a 2 x 2 grid) shows the frame in
3D (:func:`eetrack.reporting.overlays.frame_3d_view`).

Codec. OpenCV's ``VideoWriter`` is tried with H.264 (FourCC ``avc1``, the most widely playable
MP4), then MPEG-4 part 2 (``mp4v``, which every OpenCV build with FFmpeg writes, e.g.
``opencv-python-headless`` from PyPI, whose FFmpeg has no H.264 encoder), then Motion JPEG in an
AVI file (``MJPG``, OpenCV's built-in writer; the file's suffix becomes ``.avi``). A target named
``*.avi`` goes to Motion JPEG directly. :func:`export_video` says which was used. The frame size
is padded to even numbers of pixels, which H.264 needs.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from eetrack.export.exports import (
    ExportError,
    check_replaceable,
    check_same_sequence,
    load_output,
)
from eetrack.geometry.projection import NEAR_M, default_template, project_parts
from eetrack.io.owned_folder import note_written
from eetrack.io.safe_write import atomic_path, check_target
from eetrack.io.sequence import SequenceError, SequenceFolder
from eetrack.reporting.overlays import (
    GROUNDTRUTH_COLOR,
    OVERLAY_PX_PER_LINE_PX,
    OVERLAY_TEMPLATE_DENSITY,
    draw_cones,
    draw_skeleton,
    frame_3d_view,
    tile_images,
)

__all__ = ["CODECS", "TRACKED_COLOR", "export_video"]

#: (FourCC, file suffix) in the order they are tried for an .mp4 target
CODECS = (("avc1", ".mp4"), ("mp4v", ".mp4"), ("MJPG", ".avi"))
#: BGR colour of the tracked joints' skeleton
TRACKED_COLOR: tuple[int, int, int] = (255, 255, 255)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


class _CodecUnavailable(Exception):
    """OpenCV cannot open a writer of this codec: try the next one."""


def _write_video(grids, path: Path, fps: float, frames: int) -> tuple[Path, str]:
    """Write the video frames ``grids`` with the first codec of :data:`CODECS` that OpenCV opens.

    Only MJPG for an .avi target. The video is written atomically
    (:func:`eetrack.io.safe_write.atomic_path`) and, before it replaces anything, read back
    whole: OpenCV's writer reports no write error (a full disk gives a cut, unplayable file).

    Parameters
    ----------
    grids : iterator of ndarray of shape (H, W, 3) uint8
        The frames, one size (even numbers of pixels).
    path : Path
        The target; its suffix becomes that of the codec used.
    fps : float
    frames : int
        How many frames ``grids`` yields.

    Returns
    -------
    (Path, str)
        The file written and the codec's FourCC.

    Raises
    ------
    ExportError
        If no codec opens, or fewer than ``frames`` frames can be read back.
    """
    codecs = CODECS if path.suffix.lower() == ".mp4" else CODECS[-1:]
    first = next(grids)
    size = first.shape[1::-1]
    for fourcc, codec_suffix in codecs:
        target = check_target(path.with_suffix(codec_suffix))
        try:
            with atomic_path(target) as temporary:
                writer = _open_writer(temporary, fourcc, fps, size)
                try:
                    writer.write(first)
                    for grid in grids:
                        writer.write(grid)
                finally:
                    writer.release()
                _check_readable(temporary, target, frames)
        except _CodecUnavailable:
            continue
        return target, fourcc
    raise ExportError(f"{path}: OpenCV could not open a video writer for "
                      f"{', '.join(c for c, _ in codecs)}")


def _open_writer(path: Path, fourcc: str, fps: float, size: tuple[int, int]) -> cv2.VideoWriter:
    """OpenCV's writer of ``fourcc`` into ``path``; :class:`_CodecUnavailable` if none opens."""
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # failed tries are normal
    try:
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, size)
    finally:
        cv2.utils.logging.setLogLevel(level)
    if not writer.isOpened():
        writer.release()
        raise _CodecUnavailable(fourcc)
    return writer


def _pixels(camera, joints: np.ndarray) -> np.ndarray:
    """Pixels (15, 2) of joints (15, 3); NaN for joints behind the camera or not finite."""
    px, depth = camera.project(np.nan_to_num(joints), return_depth=True)
    seen = (depth > NEAR_M) & np.isfinite(joints).all(axis=-1)
    return np.where(seen[:, None], px, np.nan)


def _grid(sequence: SequenceFolder, frame: int, joints: np.ndarray, radius_m: np.ndarray,
          template, groundtruth: np.ndarray | None, max_width: int) -> np.ndarray:
    """The tiled views of one frame with the overlays drawn, padded to even dimensions."""
    tracked = bool(np.isfinite(joints).all())
    proj = project_parts(joints[None], radius_m, sequence.cameras) if tracked else None
    views = []
    for c, camera in enumerate(sequence.cameras):
        thickness = max(1, round(min(camera.size) / OVERLAY_PX_PER_LINE_PX))
        view = sequence.image(frame, c)
        if tracked:
            view = draw_cones(view, proj, 0, c, template, thickness=thickness, legend=c == 0)
        else:
            cv2.putText(view, "not tracked", (10, view.shape[0] // 2), _FONT, 0.8, (0, 0, 255), 2,
                        cv2.LINE_AA)
        if groundtruth is not None:  # under the tracked joints, in larger circles
            view = draw_skeleton(view, _pixels(camera, groundtruth), GROUNDTRUTH_COLOR,
                                 radius=2 + thickness, thickness=thickness)
        if tracked:
            view = draw_skeleton(view, _pixels(camera, joints), TRACKED_COLOR,
                                 radius=1 + thickness, thickness=thickness)
        views.append(view)
    labels = [f"{name}  frame {frame}" for name in sequence.camera_names]
    cols = int(np.ceil(np.sqrt(len(views))))
    if cols * int(np.ceil(len(views) / cols)) > len(views):  # an empty tile: the frame in 3D
        views.append(frame_3d_view(sequence, joints, groundtruth, views[0].shape[1::-1]))
        labels.append(f"3D  frame {frame}")
    grid = tile_images(views, labels, max_width)
    legend = [("tracked", TRACKED_COLOR)] + ([("ground truth", GROUNDTRUTH_COLOR)]
                                             if groundtruth is not None else [])
    for k, (text, color) in enumerate(legend):
        cv2.putText(grid, text, (grid.shape[1] - 120, 20 + 18 * k), _FONT, 0.5, color, 1,
                    cv2.LINE_AA)
    return np.pad(grid, ((0, grid.shape[0] % 2), (0, grid.shape[1] % 2), (0, 0)))


def export_video(output, path=None, sequence=None, fps: float | None = None,
                 groundtruth: bool = True, max_width: int = 1600, progress: bool = True,
                 overwrite: bool = True) -> dict:
    """Write the overlay video of an output folder (module docstring).

    Parameters
    ----------
    output : str or Path
        The tracking output folder.
    path : str or Path, optional
        The video to write, ``.mp4`` or ``.avi``; default ``overlay.mp4`` in the output folder.
        Where no MP4 codec opens, the video is written beside it as ``.avi`` (Motion JPEG).
    sequence : str or Path, optional
        The sequence folder whose images are drawn on; default ``report.json``'s ``"sequence"``.
    fps : float, optional
        The video's frame rate; default the sequence's.
    groundtruth : bool
        Draw the sequence's ground truth, where it has one.
    max_width : int
        The tiled frame is shrunk to at most this many pixels wide.
    progress : bool
        Show a progress bar.
    overwrite : bool
        Replace an existing video outside the output folder
        (:func:`eetrack.export.exports.check_replaceable`).

    Returns
    -------
    dict
        ``path`` (the file written), ``codec`` (its FourCC), ``frames`` (video frames) and
        ``fps``.

    Raises
    ------
    ExportError
        If the output folder cannot be exported (:func:`eetrack.export.exports.load_output`), the
        sequence is not reachable, or no codec opens.
    """
    tracked = load_output(output, sequence, fps)
    if tracked.sequence is None or not tracked.sequence.is_dir():
        raise ExportError(f"{tracked.path / 'report.json'}: the sequence {tracked.sequence} is not "
                          "reachable; the video needs its images: pass --sequence SEQ")
    target = tracked.path / "overlay.mp4" if path is None else Path(path)
    if target.suffix.lower() not in (".mp4", ".avi"):
        raise ExportError(f"{target}: the overlay video is written as .mp4 (or .avi)")
    if not target.parent.is_dir():
        raise ExportError(f"{target}: no such folder {target.parent}")
    check_target(target)
    check_replaceable(target, tracked, overwrite)
    try:
        seq = SequenceFolder.open(tracked.sequence)
    except SequenceError as err:
        raise ExportError(str(err)) from None
    with seq:
        check_same_sequence(tracked.report, tracked.path / "report.json", seq.camera_names,
                            seq.path)
        if tracked.frames[-1] >= seq.n_frames:
            raise ExportError(f"{tracked.path / 'joints.npz'}: frames up to {tracked.frames[-1]} "
                              f"but {seq.path} has {seq.n_frames}")
        radius_m = tracked.body(seq).radii_array()
        template = default_template(OVERLAY_TEMPLATE_DENSITY)
        gt = seq.groundtruth if groundtruth else None
        grids = (_grid(seq, frame, tracked.joints[row], radius_m, template,
                       gt.joints[frame] if gt is not None and gt.valid[frame] else None,
                       max_width)
                 for row, frame in enumerate(tqdm(tracked.frames.tolist(), desc="overlay video",
                                                  unit="frame", disable=not progress)))
        written, codec = _write_video(grids, target, tracked.fps, int(tracked.frames.size))
    note_written(written)  # eetrack's own, where it lies in the output folder
    return {"path": written, "codec": codec, "frames": int(tracked.frames.size),
            "fps": tracked.fps}


def _check_readable(temporary: Path, target: Path, frames: int) -> None:
    """Reopen the written video and check that all its ``frames`` frames can be read.

    Raises
    ------
    ExportError
        If fewer than ``frames`` frames can be read back (``target`` is left as it was).
    """
    capture = cv2.VideoCapture(str(temporary))
    readable = 0
    try:
        while capture.isOpened() and capture.grab():
            readable += 1
    finally:
        capture.release()
    if readable != frames:
        raise ExportError(f"{target}: the video written holds {readable} readable frames of "
                          f"{frames} (a full disk, or a codec failure); nothing was written")
