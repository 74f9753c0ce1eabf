"""The cameras' first extrinsics, chained through the board poses that several cameras share.

The cameras form a graph: two are joined when they see the board in the same frame. From the
first camera, the camera that shares the most frames with those already placed is placed next:
every shared frame gives one estimate of its pose (the board's world pose from the placed
cameras times the board's pose in the new camera, inverted); the estimates are averaged
(rotations by :meth:`scipy.spatial.transform.Rotation.mean`). A camera that shares no frame
with the placed ones is an error naming the groups of cameras.

A checkerboard's corners are found up to a half turn (the pattern looks the same turned by 180
degrees): in every frame, a camera's corner order is kept or reversed so that its estimates agree
with each other (the wrong order gives estimates that scatter with the board's pose). ChArUco
corners carry their ids and are never reversed.

The world frame is the board's pose in the reference frame (the first frame that the first
camera shares with another), turned by :func:`world_from_board_axes`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eetrack.calibration.detect import CalibrationFailed
from eetrack.geometry.boards import Board

__all__ = ["Chain", "chain_cameras", "half_turn", "world_from_board_axes"]


def world_from_board_axes(floor: bool) -> np.ndarray:
    """The world's axes in the reference board's frame, as a 4 x 4 ``world_from_board``.

    ``floor=False`` (a board held upright, its printed rows level): X along the board's rows
    (board x), Z up the board (board -y), Y into the board (board z), away from the cameras that
    see its face. ``floor=True`` (the board lies face up on the floor): X = board x,
    Y = board -y, Z = board -z, up out of its face; the floor is the plane z = 0. The origin is
    the board's origin (the outer corner of its first square) in both.
    """
    M = np.eye(4)
    if floor:
        M[:3, :3] = np.diag([1.0, -1.0, -1.0])
    else:
        M[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
    return M


def half_turn(board: Board) -> np.ndarray:
    """The board turned by 180 degrees about its centre's normal, 4 x 4 (board -> board).

    A checkerboard's corner ``i`` of one order is corner ``N - 1 - i`` of the reversed order:
    ``camera_from_board @ half_turn`` is the pose of the reversed order.
    """
    corners = board.corners
    centre = 0.5 * (corners[0] + corners[-1])
    F = np.diag([-1.0, -1.0, 1.0, 1.0])
    F[:2, 3] = 2 * centre[:2]
    return F


@dataclass(frozen=True)
class Chain:
    """The chained first estimate of every camera and board pose.

    Attributes
    ----------
    world_from_camera : ndarray of shape (C, 4, 4)
    frames : ndarray of shape (B,), int
        Every frame in which some camera sees the board, increasing.
    world_from_board : ndarray of shape (B, 4, 4)
        The board's pose in each of ``frames``.
    reversed : list of ndarray of shape (V_c,), bool
        Per camera and view, whether its corner order is reversed (checkerboards only).
    reference_frame : int
        The frame whose board pose defines the world.
    """

    world_from_camera: np.ndarray
    frames: np.ndarray
    world_from_board: np.ndarray
    reversed: list
    reference_frame: int


def _inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _mean_pose(poses: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_matrix(poses[:, :3, :3]).mean().as_matrix()
    out[:3, 3] = np.median(poses[:, :3, 3], axis=0)
    return out


def _spread(poses: np.ndarray) -> float:
    """How far a set of pose estimates scatter: rotation (rad) + translation (m) about the mean."""
    mean = _mean_pose(poses)
    rot = (Rotation.from_matrix(poses[:, :3, :3]) * Rotation.from_matrix(mean[:3, :3]).inv())
    return float(np.mean(rot.magnitude()) + np.mean(np.linalg.norm(
        poses[:, :3, 3] - mean[:3, 3], axis=1)))


def _place(known: dict, views: dict, flips: list) -> tuple[np.ndarray, dict]:
    """``world_from_camera`` of a new camera from the frames whose board pose is ``known``.

    ``views`` maps the camera's frames to ``camera_from_board``; returns the pose and the
    chosen flip (index into ``flips``) of every shared frame.
    """
    shared = [f for f in views if f in known]
    best = None
    for first in range(len(flips)):  # the first frame's order fixes the others' choice
        ref = known[shared[0]] @ _inv(views[shared[0]] @ flips[first])
        choice = {shared[0]: first}
        estimates = [ref]
        for f in shared[1:]:
            cands = [known[f] @ _inv(views[f] @ F) for F in flips]
            dist = [np.linalg.norm(c[:3, :3] - ref[:3, :3]) + np.linalg.norm(c[:3, 3] - ref[:3, 3])
                    for c in cands]
            choice[f] = int(np.argmin(dist))
            estimates.append(cands[choice[f]])
        estimates = np.array(estimates)
        spread = _spread(estimates)
        if best is None or spread < best[0]:
            best = (spread, _mean_pose(estimates), choice)
    return best[1], best[2]


def _disconnected(names: list, placed: set, frame_sets: list) -> CalibrationFailed:
    rest = [i for i in range(len(names)) if i not in placed]
    partners = {names[i]: sorted(names[j] for j in rest if j != i and frame_sets[i] & frame_sets[j])
                for i in rest}
    detail = "; ".join(f"{n} shares views only with {', '.join(p)}" if p else
                       f"{n} shares no view with any camera" for n, p in partners.items())
    return CalibrationFailed(
        f"camera(s) {', '.join(names[i] for i in rest)} never see the board at the same time as "
        f"{', '.join(names[i] for i in sorted(placed))} ({detail}): show the board to them "
        "together with a calibrated neighbour")


def chain_cameras(board: Board, names: list, frames: list, poses: list,
                  floor: bool = False) -> Chain:
    """Chain the cameras through their shared board views (the module docstring).

    Parameters
    ----------
    board : Board
    names : list of str
        Camera names, the first camera first.
    frames : list of list of int
        Per camera, the frames of its views.
    poses : list of ndarray of shape (V_c, 4, 4)
        Per camera, ``camera_from_board`` of its views.
    floor : bool
        The reference pose lies on the floor (:func:`world_from_board_axes`).

    Returns
    -------
    Chain

    Raises
    ------
    CalibrationFailed
        Fewer than two cameras, or a camera that shares no board view with the others.
    """
    C = len(names)
    if C < 2:
        raise CalibrationFailed(f"{C} camera{'s' * (C != 1)} given: a calibration of "
                                "extrinsics needs at least two")
    frame_sets = [set(f) for f in frames]
    common = sorted(f for f in frame_sets[0] if any(f in s for s in frame_sets[1:]))
    if not common:
        raise _disconnected(names, {0}, frame_sets)
    reference = common[0]
    flips = [np.eye(4)] if board.kind == "charuco" else [np.eye(4), half_turn(board)]
    views = [dict(zip(f, p, strict=True)) for f, p in zip(frames, poses, strict=True)]
    world = np.zeros((C, 4, 4))
    world[0] = world_from_board_axes(floor) @ _inv(views[0][reference])
    flip_of = [dict.fromkeys(frames[0], 0)] + [{} for _ in range(1, C)]
    known = {f: world[0] @ views[0][f] for f in frames[0]}
    placed = {0}
    while len(placed) < C:
        counts = {c: len(frame_sets[c] & known.keys()) for c in range(C) if c not in placed}
        c = max(counts, key=counts.get)
        if counts[c] == 0:
            raise _disconnected(names, placed, frame_sets)
        world[c], flip_of[c] = _place(known, views[c], flips)
        for f in frames[c]:
            flip_of[c].setdefault(f, 0)
            known.setdefault(f, world[c] @ views[c][f] @ flips[flip_of[c][f]])
        placed.add(c)
    all_frames = np.array(sorted(known))
    return Chain(world_from_camera=world, frames=all_frames,
                 world_from_board=np.array([known[f] for f in all_frames]),
                 reversed=[np.array([flip_of[c][f] == 1 for f in frames[c]], bool)
                           for c in range(C)],
                 reference_frame=reference)
