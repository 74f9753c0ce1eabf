"""Calibrating cameras from a calibration board seen in their synchronised frames.

1. The board in every frame of every camera (:mod:`~eetrack.calibration.detect`).
2. Per camera, its intrinsics and every view's board pose (:mod:`~eetrack.calibration.intrinsics`).
3. The extrinsics chained through the frames several cameras share
   (:mod:`~eetrack.calibration.extrinsics`).
4. One bundle adjustment of everything (:mod:`~eetrack.calibration.bundle`): every camera's
   extrinsics and intrinsics ``f, cx, cy, k1, k2, p1, p2`` and the board's pose in every frame,
   the reference frame's pose fixed (the world frame), robust loss.

The world frame is the board's pose in the reference frame, the first frame that the first
camera shares with another camera: its origin is the board's origin (the outer corner of the
first square), Z up the board held upright, or up out of its face with ``floor=True`` (the board
lies on the floor there, the floor is z = 0); see
:func:`~eetrack.calibration.extrinsics.world_from_board_axes`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from eetrack.calibration.bundle import (
    INTRINSICS,
    BundleResult,
    PoseObservations,
    bundle_adjust,
)
from eetrack.calibration.detect import CalibrationFailed, CameraDetections
from eetrack.calibration.extrinsics import chain_cameras, world_from_board_axes
from eetrack.calibration.intrinsics import calibrate_intrinsics, view_poses
from eetrack.geometry.boards import Board
from eetrack.geometry.cameras import Camera

__all__ = ["BoardCalibration", "calibrate_board", "check_detections", "world_frame_text"]


@dataclass(frozen=True)
class BoardCalibration:
    """A calibration from a board, and how well it fits.

    Attributes
    ----------
    cameras : list of Camera
        The calibrated cameras, in the input order.
    board : Board
    single : list of Intrinsics
        Each camera's own intrinsic calibration (before the joint refinement).
    bundle : BundleResult
        The joint refinement: residuals, RMS per camera and per pair.
    frames : ndarray of shape (B,), int
        Frames in which some camera sees the board.
    views : dict of str to int
        Views of the board per camera.
    shared : dict of (str, str) to int
        Frames that two cameras share.
    reference_frame : int
        The frame whose board pose is the world.
    floor : bool
        Whether the reference pose is the floor.
    """

    cameras: list
    board: Board
    single: list
    bundle: BundleResult
    frames: np.ndarray
    views: dict
    shared: dict
    reference_frame: int
    floor: bool


def world_frame_text(reference_frame: int, camera: str, floor: bool) -> str:
    """One sentence that states the world frame of a board calibration."""
    if floor:
        axes = "Z up out of its face, the board (the floor) the plane z = 0"
    else:
        axes = "X along its rows, Z up the board, Y into the board"
    return (f"the board's pose in frame {reference_frame} (the first frame {camera} shares "
            f"with another camera): origin at the board's first square's outer corner, {axes}")


def check_detections(detections: Sequence[CameraDetections], board: Board) -> None:
    """Refuse cameras that never see the board, naming the likely cause.

    Raises
    ------
    CalibrationFailed
        Fewer than two cameras, duplicate camera names, or a camera with no view of the board
        (with the marker ids it saw instead, when the board's specification does not match).
    """
    names = [d.name for d in detections]
    if len(names) < 2:
        raise CalibrationFailed(f"{len(names)} camera given: a calibration needs at least two "
                                "(one folder or video per camera)")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise CalibrationFailed(f"camera name(s) {twice} given twice: each camera is named "
                                "after its folder or video stem, which must differ")
    for d in detections:
        if d.frames:
            continue
        if d.foreign_markers:
            ids = sorted(d.foreign_markers)
            raise CalibrationFailed(
                f"camera {d.name}: no board found in {d.n_frames} frames, but markers with ids "
                f"{ids[0]}..{ids[-1]} that a {board.spec} board does not have (its ids are 0.."
                f"{board.n_markers - 1}): does --board match the printed board?")
        if d.marker_frames:
            raise CalibrationFailed(
                f"camera {d.name}: no board found in {d.n_frames} frames, though its markers "
                f"were seen in {d.marker_frames}: does --board {board.spec} (COLSxROWS, the "
                "marker size) match the printed board?")
        raise CalibrationFailed(f"camera {d.name}: no board found in {d.n_frames} frames "
                                f"(looked for {board.spec})")


def _observations(detections, chain, board: Board) -> PoseObservations:
    index = {int(f): b for b, f in enumerate(chain.frames)}
    cam, pose, local, pix = [], [], [], []
    last = len(board.corners) - 1
    for c, d in enumerate(detections):
        for v, (f, ids, px) in enumerate(zip(d.frames, d.ids, d.pixels, strict=True)):
            cam.append(np.full(len(ids), c))
            pose.append(np.full(len(ids), index[f]))
            local.append(last - ids if chain.reversed[c][v] else ids)
            pix.append(px)
    return PoseObservations(*(np.concatenate(a) for a in (cam, pose, local, pix)))


def _as_vector(T: np.ndarray) -> np.ndarray:
    return np.concatenate([cv2.Rodrigues(T[:3, :3])[0].ravel(), T[:3, 3]])


def calibrate_board(detections: Sequence[CameraDetections], board: Board,
                    floor: bool = False) -> BoardCalibration:
    """Calibrate the cameras from their board detections (the module docstring's steps).

    Parameters
    ----------
    detections : sequence of CameraDetections
        One per camera, the first camera first (it fixes the world frame).
    board : Board
    floor : bool
        The reference pose lies on the floor.

    Returns
    -------
    BoardCalibration

    Raises
    ------
    CalibrationFailed
        Naming the camera and the cause (:func:`check_detections`, the intrinsics' and the
        chain's checks).
    """
    check_detections(detections, board)
    single = [calibrate_intrinsics(board, d) for d in detections]
    poses = [view_poses(board, d, s.camera) for d, s in zip(detections, single, strict=True)]
    names = [d.name for d in detections]
    chain = chain_cameras(board, names, [d.frames for d in detections], poses, floor=floor)
    start = []
    for s, T in zip(single, chain.world_from_camera, strict=True):
        cam_from_world = np.linalg.inv(T)
        start.append(Camera(s.camera.name, s.camera.size, s.camera.K, s.camera.dist,
                            cam_from_world[:3, :3], cam_from_world[:3, 3]))
    ref = int(np.searchsorted(chain.frames, chain.reference_frame))
    board_poses = np.array([_as_vector(T) for T in chain.world_from_board])
    board_poses[ref] = _as_vector(world_from_board_axes(floor))  # the world, exactly
    result = bundle_adjust(start, poses=board_poses, local_points=board.corners,
                           pose_obs=_observations(detections, chain, board),
                           refine_intrinsics=INTRINSICS, fixed_cameras=(), fixed_poses=(ref,))
    sets = [set(d.frames) for d in detections]
    shared = {(names[a], names[b]): len(sets[a] & sets[b]) for a in range(len(names))
              for b in range(a + 1, len(names)) if sets[a] & sets[b]}
    return BoardCalibration(cameras=result.cameras, board=board, single=single, bundle=result,
                            frames=chain.frames, views={d.name: len(d.frames) for d in detections},
                            shared=shared, reference_frame=chain.reference_frame, floor=floor)

