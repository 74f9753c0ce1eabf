"""Overlays of a run of several people: every person's skeleton in its own colour, every camera.

:func:`save_people_overlays` writes ``overlay_<frame>.png`` into a ``--people all`` output
folder's ``overlays/``: per camera the frame with each tracked person's 15 joints drawn as a
skeleton (:func:`eetrack.reporting.overlays.draw_skeleton`) in the colour of its identity
(:data:`PERSON_COLORS`, by id, so a person keeps its colour over frames and runs) and its id
written beside its head, the cameras tiled as the one-person overlays
(:func:`eetrack.reporting.overlays.tile_images`). A person's cones are in its own folder's
overlays (``person_<id>/overlays``).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from eetrack.geometry.body import JOINT_NAMES, J
from eetrack.geometry.projection import NEAR_M
from eetrack.io.safe_write import atomic_path
from eetrack.reporting.overlays import OVERLAY_PX_PER_LINE_PX, draw_skeleton, tile_images
from eetrack.shapes import check_shape

__all__ = ["PERSON_COLORS", "person_color", "save_people_overlays"]

#: BGR colours of the people, by id (id 1 the first): distinct hues, then again.
PERSON_COLORS = ((0, 200, 255), (255, 120, 0), (60, 220, 60), (200, 60, 255), (0, 60, 230),
                 (230, 230, 0))


def person_color(person_id: int) -> tuple[int, int, int]:
    """The BGR colour of the person with id ``person_id`` (from 1)."""
    return PERSON_COLORS[(int(person_id) - 1) % len(PERSON_COLORS)]


def _view(image: np.ndarray, camera, joints: np.ndarray, person_ids: np.ndarray) -> np.ndarray:
    """One camera's frame with every person's joints (P, 15, 3) drawn in its colour."""
    thickness = max(1, round(min(camera.size) / OVERLAY_PX_PER_LINE_PX))
    for person, pid in zip(joints, person_ids, strict=True):
        if not np.isfinite(person).all():
            continue
        pixels, depth = camera.project(person, return_depth=True)
        pixels = np.where((depth > NEAR_M)[:, None], pixels, np.nan)
        image = draw_skeleton(image, pixels, color=person_color(pid), radius=2 + thickness,
                              thickness=thickness)
        if np.isfinite(pixels[J["head"]]).all():
            u, v = np.round(pixels[J["head"]]).astype(int)
            cv2.putText(image, str(int(pid)), (int(u) + 6, int(v) - 6), cv2.FONT_HERSHEY_SIMPLEX,
                        0.4 * thickness + 0.2, person_color(pid), thickness, cv2.LINE_AA)
    return image


def save_people_overlays(sequence, joints: np.ndarray, frames: np.ndarray,
                         person_ids: np.ndarray, out_dir, max_frames: int = 6,
                         max_width: int = 1600) -> list[Path]:
    """Write the overlays of several people for a few frames (see the module docstring).

    Parameters
    ----------
    sequence : SequenceFolder
    joints : ndarray of shape (P, T, 15, 3)
        Every person's joints, metres, NaN where the person is not tracked.
    frames : ndarray of shape (T,) int
        The sequence frames of the rows.
    person_ids : ndarray of shape (P,) int
    out_dir : str or Path
        Created if needed.
    max_frames : int
        At most this many overlays, evenly spaced over the frames where someone is tracked.
    max_width : int
        Width limit of each PNG, pixels.

    Returns
    -------
    list of Path
        The PNG files, in frame order.
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape(joints, ("P", len(frames), len(JOINT_NAMES), 3), "joints",
                where="save_people_overlays")
    tracked = np.flatnonzero(np.isfinite(joints).all(axis=(2, 3)).any(axis=0))
    if max_frames < 1:
        raise ValueError(f"save_people_overlays: max_frames must be positive, got {max_frames}")
    pick = tracked[np.unique(np.round(np.linspace(0, len(tracked) - 1,
                                                  min(len(tracked), max_frames))).astype(int))] \
        if len(tracked) else []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for row in pick:
        frame = int(frames[row])
        views = [_view(sequence.image(frame, c), camera, joints[:, row], person_ids)
                 for c, camera in enumerate(sequence.cameras)]
        grid = tile_images(views, [f"{name}  frame {frame}" for name in sequence.camera_names],
                           max_width)
        path = out_dir / f"overlay_{frame:06d}.png"
        with atomic_path(path) as tmp:
            if not cv2.imwrite(str(tmp), grid):
                raise ValueError(f"save_people_overlays: OpenCV could not write {path}")
        paths.append(path)
    return paths
