"""Image overlays: the estimated cone model and the ground truth drawn on a sequence's frames.

Overlays are drawn with OpenCV on BGR ``uint8`` images, with sub-pixel anti-aliased lines.

- :func:`draw_cones`: the estimated cone model on a frame (the paper's Fig. 7): the visible,
  self-occlusion-aware contour of every part, optionally a translucent fill of the part labels.
  Left limbs are drawn in warm colours, right limbs in cool ones (:data:`PART_COLORS`).
- :func:`draw_skeleton`: a second pose (e.g. the ground truth) as joints and bones.
- :func:`tile_images`, :func:`overlay_grid`: the per-camera overlays of one frame in one image.
- :func:`save_overlays`, :func:`overlay_video`: overlays of a tracking result on a sequence.

The error figures are in :mod:`eetrack.reporting.plots`.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from eetrack.geometry.body import JOINT_NAMES, PART_JOINTS, PART_NAMES, BodyShape
from eetrack.geometry.projection import (
    NEAR_M,
    ContourTemplate,
    ProjectedParts,
    contour_points,
    default_template,
    label_image,
    project_parts,
)
from eetrack.io.safe_write import atomic_path
from eetrack.io.sequence import GroundTruth, SequenceFolder
from eetrack.reporting.plots import skeleton_3d_image
from eetrack.shapes import check_shape

__all__ = [
    "GROUNDTRUTH_COLOR",
    "PART_COLORS",
    "SKELETON_BONES",
    "draw_cones",
    "draw_skeleton",
    "frame_3d_view",
    "overlay_grid",
    "overlay_video",
    "save_overlays",
    "tile_images",
]

#: BGR colour of every body part: left limbs warm (red, orange, pink, yellow), right limbs cool
#: (blue, cyan, violet, azure), torso and head neutral.
PART_COLORS: dict[str, tuple[int, int, int]] = {
    "torso": (235, 235, 235),
    "head": (170, 170, 170),
    "l_upperarm": (40, 40, 255),
    "l_forearm": (0, 150, 255),
    "l_thigh": (170, 60, 255),
    "l_shin": (0, 235, 255),
    "r_upperarm": (255, 60, 30),
    "r_forearm": (255, 240, 0),
    "r_thigh": (255, 40, 150),
    "r_shin": (255, 160, 0),
}
#: BGR colour of the ground-truth skeleton in overlays
GROUNDTRUTH_COLOR: tuple[int, int, int] = (60, 255, 60)
#: (J - 1, 2) joint index pairs of the skeleton's bones (parent, child)
SKELETON_BONES = np.array([[JOINT_NAMES.index(a), JOINT_NAMES.index(b)] for a, b in (
    ("pelvis", "thorax"), ("thorax", "head"),
    ("thorax", "l_shoulder"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"),
    ("thorax", "r_shoulder"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"),
    ("pelvis", "l_hip"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"),
    ("pelvis", "r_hip"), ("r_hip", "r_knee"), ("r_knee", "r_ankle"),
)], dtype=np.int64)

#: contour samples per part used by the overlays (denser than tracking's, for smooth outlines)
OVERLAY_TEMPLATE_DENSITY = 3.0
#: overlay lines are one pixel thick per this many pixels of the smaller image side
OVERLAY_PX_PER_LINE_PX = 300
_SHIFT = 4  # sub-pixel bits of OpenCV drawing coordinates
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _check_image(image: np.ndarray, where: str) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{where}: image must be a uint8 BGR array of shape (H, W, 3), "
                         f"got {image.dtype} {image.shape}")
    return image


def _fixed(points: np.ndarray) -> np.ndarray:
    """Pixel coordinates (..., 2) as OpenCV fixed-point integers with :data:`_SHIFT` bits."""
    return np.round(points * (1 << _SHIFT)).astype(np.int32)


def _font_scale(image: np.ndarray) -> float:
    return float(np.clip(min(image.shape[:2]) / 1100, 0.3, 1.0))


def _legend_rows(color_by_part: bool, groundtruth: bool = False) -> list:
    """Rows of (text, BGR colour) pairs for :func:`_draw_legend`."""
    rows = []
    if color_by_part:
        rows.append([("torso", PART_COLORS["torso"]), ("head", PART_COLORS["head"])])
        for side, word in (("l", "left"), ("r", "right")):
            rows.append([(f"{word}:", (255, 255, 255))] + [
                (kind, PART_COLORS[f"{side}_{kind}"])
                for kind in ("upperarm", "forearm", "thigh", "shin")])
    if groundtruth:
        rows.append([("ground truth", GROUNDTRUTH_COLOR)])
    return rows


def _draw_legend(image: np.ndarray, rows: list) -> None:
    """Coloured words in rows at the top-left corner, on a darkened box (in place)."""
    if not rows:
        return
    scale = _font_scale(image)
    (_, h), _ = cv2.getTextSize("Ag", _FONT, scale, 1)
    pad, gap, line = round(4 * scale / 0.4), round(6 * scale / 0.4), round(1.8 * h)
    widths = [sum(cv2.getTextSize(text, _FONT, scale, 1)[0][0] + gap for text, _ in row) - gap
              for row in rows]
    x1 = min(image.shape[1], 2 * pad + max(widths))
    y1 = min(image.shape[0], 2 * pad + line * len(rows))
    image[:y1, :x1] = image[:y1, :x1] // 3
    for r, row in enumerate(rows):
        x, y = pad, pad + r * line + h
        for text, color in row:
            cv2.putText(image, text, (x, y), _FONT, scale, color, 1, cv2.LINE_AA)
            x += cv2.getTextSize(text, _FONT, scale, 1)[0][0] + gap


def draw_cones(image: np.ndarray, proj: ProjectedParts, p: int, c: int,
               template: ContourTemplate, color_by_part: bool = True, thickness: int = 1,
               color: tuple[int, int, int] = (0, 255, 0), fill_alpha: float = 0.0,
               legend: bool = True) -> np.ndarray:
    """The cone model of one pose drawn on one camera's frame (the paper's Fig. 7).

    Every part side (left line, right line, distal cap) is drawn as polylines through its
    consecutive visible contour samples (:func:`eetrack.geometry.projection.contour_points`), so
    outlines hidden behind other parts are left out.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8, BGR
        Not modified.
    proj : ProjectedParts
        P poses in C cameras (:func:`eetrack.geometry.projection.project_parts`).
    p, c : int
        Pose and camera index.
    template : ContourTemplate
        Contour samples (:func:`eetrack.geometry.projection.default_template`; a denser one draws
        smoother outlines).
    color_by_part : bool
        Colour every part by :data:`PART_COLORS`; otherwise draw everything in ``color``.
    thickness : int
        Line thickness in pixels.
    color : (int, int, int)
        BGR colour used when ``color_by_part`` is false.
    fill_alpha : float
        Opacity in [0, 1] of a fill of the occlusion-aware part labels
        (:func:`eetrack.geometry.projection.label_image`); 0 draws outlines only.
    legend : bool
        Write the part colours at the top-left corner (only with ``color_by_part``).

    Returns
    -------
    ndarray of shape (H, W, 3), uint8, BGR
        A drawn-on copy of ``image``.
    """
    out = _check_image(image, "draw_cones").copy()
    P, C = proj.centres.shape[:2]
    if not (0 <= p < P and 0 <= c < C):
        raise ValueError(f"draw_cones: pose {p} / camera {c} out of range ({P} poses, "
                         f"{C} cameras)")
    if not 0.0 <= fill_alpha <= 1.0:
        raise ValueError(f"draw_cones: fill_alpha must be in [0, 1], got {fill_alpha}")
    palette = np.array([PART_COLORS[name] if color_by_part else color for name in PART_NAMES],
                       dtype=np.float64)
    if fill_alpha > 0:
        labels = label_image(proj, p, c, (out.shape[1], out.shape[0]))
        inside = labels >= 0
        blended = (1 - fill_alpha) * out[inside] + fill_alpha * palette[labels[inside]]
        out[inside] = np.round(blended).astype(np.uint8)
    one = ProjectedParts(proj.centres[p:p + 1, c:c + 1], proj.radius_px[p:p + 1, c:c + 1],
                         proj.depth[p:p + 1, c:c + 1], proj.radius_m)
    xy, visible = contour_points(one, template)
    xy, visible = xy[0, 0], visible[0, 0] & np.isfinite(xy[0, 0]).all(axis=-1)
    for s in range(len(PART_NAMES)):
        for kind in (0, 1, 2):
            idx = np.flatnonzero((template.part == s) & (template.kind == kind))
            # runs of consecutive visible samples: [start, stop) pairs
            edges = np.diff(np.concatenate([[0], visible[idx].astype(np.int8), [0]]))
            runs = zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)
            lines = [_fixed(xy[idx[a:b] if b - a > 1 else idx[[a, a]]])
                     for a, b in runs]
            if lines:
                cv2.polylines(out, lines, False, tuple(palette[s].tolist()), thickness,
                              cv2.LINE_AA, _SHIFT)
    if legend:
        _draw_legend(out, _legend_rows(color_by_part))
    return out


def draw_skeleton(image: np.ndarray, joints_px: np.ndarray,
                  color: tuple[int, int, int] = GROUNDTRUTH_COLOR, radius: int = 3,
                  thickness: int = 1) -> np.ndarray:
    """A 15-joint pose drawn as small circles joined by bone lines.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8, BGR
        Not modified.
    joints_px : ndarray of shape (15, 2)
        Pixel positions in :data:`eetrack.geometry.body.JOINT_NAMES` order; joints with non-finite
        coordinates (missing, or behind the camera) and their bones are left out.
    color : (int, int, int)
        BGR.
    radius, thickness : int
        Joint circle radius and line thickness, pixels.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8, BGR
        A drawn-on copy of ``image``.
    """
    out = _check_image(image, "draw_skeleton").copy()
    joints_px = np.asarray(joints_px, dtype=np.float64)
    check_shape(joints_px, (len(JOINT_NAMES), 2), "joints_px", where="draw_skeleton")
    ok = np.isfinite(joints_px).all(axis=1)
    bones = SKELETON_BONES[ok[SKELETON_BONES].all(axis=1)]
    pts = _fixed(np.where(ok[:, None], joints_px, 0.0))
    if len(bones):
        cv2.polylines(out, list(pts[bones]), False, color, thickness, cv2.LINE_AA, _SHIFT)
    for j in np.flatnonzero(ok):
        cv2.circle(out, tuple(pts[j].tolist()), radius << _SHIFT, color, thickness, cv2.LINE_AA,
                   _SHIFT)
    return out


def tile_images(images: list[np.ndarray], labels: list[str] | None = None,
                max_width: int = 1600) -> np.ndarray:
    """Tile images into a near-square grid, each with an optional label at its bottom-left.

    Parameters
    ----------
    images : list of ndarray of shape (H_i, W_i, 3), uint8, BGR
        Tiles, in row-major order; smaller ones are padded with black to the largest size.
    labels : list of str, optional
        One per image (e.g. camera names).
    max_width : int
        The grid is shrunk (keeping its aspect ratio) to at most this many pixels wide.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8, BGR
    """
    if not images:
        raise ValueError("tile_images: no images")
    images = [_check_image(im, f"tile_images (image {i})") for i, im in enumerate(images)]
    if labels is not None and len(labels) != len(images):
        raise ValueError(f"tile_images: {len(labels)} labels for {len(images)} images")
    if max_width < 1:
        raise ValueError(f"tile_images: max_width must be positive, got {max_width}")
    n = len(images)
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    th = max(im.shape[0] for im in images)
    tw = max(im.shape[1] for im in images)
    grid = np.zeros((rows * th, cols * tw, 3), dtype=np.uint8)
    for i, im in enumerate(images):
        r, c = divmod(i, cols)
        grid[r * th:r * th + im.shape[0], c * tw:c * tw + im.shape[1]] = im
    if grid.shape[1] > max_width:
        f = max_width / grid.shape[1]
        size = (max_width, max(1, round(grid.shape[0] * f)))
        grid = cv2.resize(grid, size, interpolation=cv2.INTER_AREA)
        th, tw = th * f, tw * f
    if labels is not None:
        scale = max(0.4, min(th, tw) / 900)
        base = cv2.getTextSize("Ag", _FONT, scale, 1)[1]
        for i, label in enumerate(labels):
            r, c = divmod(i, cols)
            org = (round(c * tw) + 6, round((r + 1) * th) - base - 4)
            cv2.putText(grid, label, org, _FONT, scale, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(grid, label, org, _FONT, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return grid


def overlay_grid(images: list[np.ndarray], path, labels: list[str] | None = None,
                 max_width: int = 1600) -> Path:
    """Write the per-camera overlays of one frame as one PNG (see :func:`tile_images`).

    Parameters
    ----------
    images : list of ndarray of shape (H_i, W_i, 3), uint8, BGR
    path : str or Path
        PNG file to write (parent folders are created).
    labels : list of str, optional
        One per image, e.g. camera names.
    max_width : int

    Returns
    -------
    Path
        ``path``.
    """
    grid = tile_images(images, labels, max_width)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), grid):
            raise ValueError(f"overlay_grid: OpenCV could not write {path}")
    return path


def _check_result(sequence: SequenceFolder, result_joints, frames, groundtruth, where: str):
    """Validated joints (T, 15, 3), frames (T,) and ground truth rows (T, 15, 3) or None."""
    joints = np.asarray(result_joints, dtype=np.float64)
    frames = np.asarray(frames)
    check_shape(joints, ("T", len(JOINT_NAMES), 3), "result joints", where=str(where))
    if frames.shape != joints.shape[:1] or not np.issubdtype(frames.dtype, np.integer):
        raise ValueError(f"{where}: frames must be {joints.shape[0]} integer frame numbers, got "
                         f"{frames.dtype} {frames.shape}")
    if frames.size and not (0 <= frames.min() and frames.max() < sequence.n_frames):
        raise ValueError(f"{where}: frames {frames.min()}..{frames.max()} out of range of "
                         f"{sequence.path} (0..{sequence.n_frames - 1})")
    if groundtruth is None:
        return joints, frames, None
    if isinstance(groundtruth, GroundTruth):
        if groundtruth.n_frames != sequence.n_frames:
            raise ValueError(f"{where}: ground truth has {groundtruth.n_frames} frames, "
                             f"{sequence.path} has {sequence.n_frames}")
        gt = np.where(groundtruth.valid[frames, None, None], groundtruth.joints[frames], np.nan)
    else:
        gt = np.asarray(groundtruth, dtype=np.float64)
        if gt.shape != joints.shape:
            raise ValueError(f"{where}: ground truth joints must have the result's shape "
                             f"{joints.shape}, got {gt.shape}")
    return joints, frames, gt


def _frame_overlay(sequence: SequenceFolder, joints: np.ndarray, frame: int, radius_m: np.ndarray,
                   template: ContourTemplate, gt_joints: np.ndarray | None,
                   max_width: int) -> np.ndarray:
    """The grid of every camera's frame with the cones (and the ground truth) drawn on.

    The colour legend is drawn once, in the first camera's view.
    """
    proj = project_parts(joints[None], radius_m, sequence.cameras)
    views = []
    for c, cam in enumerate(sequence.cameras):
        thickness = max(1, round(min(cam.size) / OVERLAY_PX_PER_LINE_PX))
        view = draw_cones(sequence.image(int(frame), c), proj, 0, c, template,
                          thickness=thickness, legend=False)
        if gt_joints is not None:
            px, depth = cam.project(gt_joints, return_depth=True)
            view = draw_skeleton(view, np.where((depth > NEAR_M)[:, None], px, np.nan),
                                 radius=2 + thickness, thickness=thickness)
        views.append(view)
    _draw_legend(views[0], _legend_rows(True, gt_joints is not None))  # once per grid
    labels = [f"{name}  frame {frame}" for name in sequence.camera_names]
    cols = int(np.ceil(np.sqrt(len(views))))
    if cols * int(np.ceil(len(views) / cols)) > len(views):  # an empty tile: a 3D view there
        views.append(frame_3d_view(sequence, joints, gt_joints, views[0].shape[1::-1]))
        labels.append(f"3D  frame {frame}")
    return tile_images(views, labels, max_width)


def _bone_colors() -> list:
    """RGB colours in [0, 1] of :data:`SKELETON_BONES`: a bone's part's, else the torso's."""
    part_of = {tuple(PART_JOINTS[s]): name for s, name in enumerate(PART_NAMES)}
    return [tuple(c / 255 for c in PART_COLORS[part_of.get(tuple(b), "torso")][::-1])
            for b in SKELETON_BONES.tolist()]


def frame_3d_view(sequence: SequenceFolder, joints: np.ndarray, gt_joints: np.ndarray | None,
                  size: tuple[int, int]) -> np.ndarray:
    """A 3D view of one frame's estimated skeleton (part colours) and ground truth (green).

    Parameters
    ----------
    sequence : SequenceFolder
        Its cameras' centres are marked where they fall in the view.
    joints : ndarray of shape (15, 3)
        Estimated joints; not drawn when not all finite.
    gt_joints : ndarray of shape (15, 3) or None
    size : (int, int)
        Width and height, pixels.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8, BGR
        :func:`eetrack.reporting.plots.skeleton_3d_image`.
    """
    skeletons = [(joints, SKELETON_BONES, _bone_colors())]
    if gt_joints is not None:
        green = tuple(c / 255 for c in GROUNDTRUTH_COLOR[::-1])
        skeletons.insert(0, (gt_joints, SKELETON_BONES, [green] * len(SKELETON_BONES)))
    centres = np.array([-cam.R.T @ cam.t for cam in sequence.cameras])
    return skeleton_3d_image(skeletons, size, cameras=centres)


def save_overlays(sequence: SequenceFolder, result_joints: np.ndarray, frames: np.ndarray,
                  shape: BodyShape, out_dir, every: int | None = None,
                  max_frames: int | None = 6, groundtruth: GroundTruth | np.ndarray | None = None,
                  max_width: int = 1600) -> list[Path]:
    """Write ``overlay_<frame>.png``: the estimated cones in every camera, for a few frames.

    Parameters
    ----------
    sequence : SequenceFolder
    result_joints : ndarray of shape (T, 15, 3)
        Estimated joints (metres, world), one row per entry of ``frames``; rows with non-finite
        joints draw no cones.
    frames : ndarray of shape (T,) int
        Sequence frame numbers of the rows.
    shape : BodyShape
        Gives the cone radii.
    out_dir : str or Path
        Created if needed.
    every : int, optional
        Draw every ``every``-th row (from the first, at most ``max_frames``); by default
        ``max_frames`` rows evenly spaced over the result.
    max_frames : int or None
        At most this many overlays; None for no limit.
    groundtruth : GroundTruth or ndarray of shape (T, 15, 3), optional
        Drawn as a skeleton (:data:`GROUNDTRUTH_COLOR`): a :class:`GroundTruth` of the sequence
        (indexed by frame number, invalid frames left out) or joints aligned with
        ``result_joints`` (NaN where missing).
    max_width : int
        Width limit of each PNG in pixels.

    Returns
    -------
    list of Path
        The PNG files, in frame order.
    """
    joints, frames, gt = _check_result(sequence, result_joints, frames, groundtruth,
                                       "save_overlays")
    T = joints.shape[0]
    if every is not None and every < 1:
        raise ValueError(f"save_overlays: every must be a positive integer, got {every}")
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"save_overlays: max_frames must be positive or None, got {max_frames}")
    if every is None:
        n = T if max_frames is None else min(T, max_frames)
        rows = np.unique(np.round(np.linspace(0, T - 1, n)).astype(np.int64)) if n else []
    else:
        rows = np.arange(0, T, every)[:max_frames]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    template = default_template(OVERLAY_TEMPLATE_DENSITY)
    radius_m = shape.radii_array()
    paths = []
    for i in rows:
        grid = _frame_overlay(sequence, joints[i], int(frames[i]), radius_m, template,
                              None if gt is None else gt[i], max_width)
        path = out_dir / f"overlay_{int(frames[i]):06d}.png"
        if not cv2.imwrite(str(path), grid):
            raise ValueError(f"save_overlays: OpenCV could not write {path}")
        paths.append(path)
    return paths


def overlay_video(sequence: SequenceFolder, result_joints: np.ndarray, frames: np.ndarray,
                  shape: BodyShape, path, groundtruth: GroundTruth | np.ndarray | None = None,
                  fps: float | None = None, max_width: int = 1600) -> Path:
    """Write an mp4 (mp4v) of the overlay grids of every result frame.

    Parameters
    ----------
    sequence, result_joints, frames, shape, groundtruth, max_width
        As for :func:`save_overlays`.
    path : str or Path
        Video file to write (parent folders are created).
    fps : float, optional
        Default: the sequence's frame rate.

    Returns
    -------
    Path
        ``path``.
    """
    joints, frames, gt = _check_result(sequence, result_joints, frames, groundtruth,
                                       "overlay_video")
    if joints.shape[0] == 0:
        raise ValueError("overlay_video: no frames to write")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    template = default_template(OVERLAY_TEMPLATE_DENSITY)
    radius_m = shape.radii_array()
    writer = None
    try:
        for i, frame in enumerate(frames):
            grid = _frame_overlay(sequence, joints[i], int(frame), radius_m, template,
                                  None if gt is None else gt[i], max_width)
            if writer is None:
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"),
                                         float(fps or sequence.fps), grid.shape[1::-1])
                if not writer.isOpened():
                    raise ValueError(f"overlay_video: OpenCV could not open {path} for writing")
            writer.write(grid)
    finally:
        if writer is not None:
            writer.release()
    return path
