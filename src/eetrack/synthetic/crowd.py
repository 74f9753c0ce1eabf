"""Synthetic sequences of several people whose paths cross, with each person's ground truth.

:func:`crossing_walks` places P walks (mocap clips or procedural gaits, each a (T, 15, 3)
array) in the capture volume of :func:`eetrack.synthetic.sequences.default_cameras`: the first two
walk in opposite directions on parallel lines ``separation_m`` apart and pass each other at the
middle frame (from a camera on the line through them, one hides the other); a third walks across
both lines at x = -0.9 m (crossing them while the others are 1.4 m away, and hiding them from the
cameras on the far side), a fourth the other way at x = 0.9 m; more are placed on a circle.
:func:`synthesize_people` renders them with their own looks (a z-buffer over all bodies,
:func:`eetrack.synthetic.render.render_people`) and writes the sequence folder with
``groundtruth_people.npz`` (:mod:`eetrack.datasets.people_truth`); ``alone = p`` renders the same
scene (room, looks, cameras) with person ``p`` only, as a single-person sequence with its
``groundtruth.npz``: the reference a multi-person run is compared with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from eetrack.datasets.people_truth import PEOPLE_TRUTH_FILE, PeopleTruth
from eetrack.geometry.body import JOINT_NAMES, BodyShape
from eetrack.geometry.cameras import Camera
from eetrack.io.sequence import write_sequence
from eetrack.synthetic.render import pixel_rays, render_people, sensor_effects
from eetrack.synthetic.room import room_background
from eetrack.synthetic.subject import SubjectAppearance

__all__ = ["crossing_walks", "synthesize_people"]

PELVIS = JOINT_NAMES.index("pelvis")
#: (heading, the path's middle (x, y) in metres) of the first four people, see the module doc.
PATHS = ((0.0, (0.0, 0.5)), (np.pi, (0.0, -0.5)), (0.5 * np.pi, (-0.9, 0.0)),
         (-0.5 * np.pi, (0.9, 0.0)))


def _placed(walk: np.ndarray, n_frames: int, heading: float, through: np.ndarray,
            shift: int) -> np.ndarray:
    """``walk`` turned to ``heading`` with its middle frame's pelvis at ``through``, (T, 15, 3).

    The window of ``n_frames`` is centred on the walk's middle, ``shift`` frames later; frames
    the walk does not have are NaN (the person is not in the scene).
    """
    mid = len(walk) // 2
    lo, hi = max(mid - 5, 0), min(mid + 5, len(walk) - 1)
    step = walk[hi, PELVIS, :2] - walk[lo, PELVIS, :2]
    turn = heading - np.arctan2(step[1], step[0])
    c, s = np.cos(turn), np.sin(turn)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre = np.array([*walk[mid, PELVIS, :2], 0.0])
    moved = (walk - centre) @ R.T + np.array([*through, 0.0])
    out = np.full((n_frames, len(JOINT_NAMES), 3), np.nan)
    first = mid - n_frames // 2 - shift  # walk frame shown at output frame 0
    t = np.arange(n_frames)
    inside = (first + t >= 0) & (first + t < len(walk))
    out[inside] = moved[first + t[inside]]
    return out


def crossing_walks(walks, n_frames: int, separation_m: float = 1.0,
                   shifts=None) -> np.ndarray:
    """Several walks placed so that their paths cross in the capture volume.

    Parameters
    ----------
    walks : sequence of ndarray of shape (T_p, 15, 3)
        Each person's joints (metres, Z up, floor at z = 0), at the sequence's frame rate.
    n_frames : int
        Frames of the scene T.
    separation_m : float
        Distance between the parallel paths of the first two people.
    shifts : sequence of int, optional
        Per person, how many frames after the scene's middle it reaches its path's middle
        (default 0 for all: the first two pass each other at the middle frame).

    Returns
    -------
    ndarray of shape (P, T, 15, 3)
        NaN where a walk is too short to cover the scene.
    """
    shifts = [0] * len(walks) if shifts is None else list(shifts)
    if len(shifts) != len(walks):
        raise ValueError(f"shifts must have one value per walk, got {len(shifts)}")
    placed = []
    for p, (walk, shift) in enumerate(zip(walks, shifts, strict=True)):
        if p < len(PATHS):
            heading, through = PATHS[p][0], np.array(PATHS[p][1])
            through = through * separation_m if p < 2 else through
        else:
            heading = 2 * np.pi * p / len(walks)
            through = 1.1 * np.array([-np.sin(heading), np.cos(heading)])
        placed.append(_placed(np.asarray(walk, dtype=np.float64), n_frames, heading, through,
                              int(shift)))
    return np.stack(placed)


def synthesize_people(out, people: np.ndarray, fps: float, cameras: list[Camera], seed: int,
                      alone: int | None = None, progress: bool = False,
                      image_format: str = "png") -> Path:
    """Render several people and write a sequence folder with each person's ground truth.

    Parameters
    ----------
    out : str or Path
        Sequence folder to create (must not exist or be empty).
    people : ndarray of shape (P, T, 15, 3)
        Joints of every person, metres; NaN in frames where a person is not in the scene.
    fps : float
    cameras : list of Camera
    seed : int
        Draws every person's looks, the room and the sensor noise (the same with ``alone``).
    alone : int, optional
        Render only this person (an index), as a single-person sequence with ``groundtruth.npz``.
    progress : bool
    image_format : str

    Returns
    -------
    Path
        The folder with ``groundtruth_people.npz`` (or ``groundtruth.npz`` with ``alone``);
        sequence.toml tells no stature (each person's body is measured by the tracker's start,
        alone or not).
    """
    truth = PeopleTruth(people)
    if alone is not None and not 0 <= alone < truth.n_people:
        raise ValueError(f"alone must be a person index below {truth.n_people}, got {alone}")
    if not truth.valid.any(axis=1).all():
        raise ValueError("every person needs at least one frame with finite joints")
    statures = [BodyShape.from_joints(j[v]).stature_m for j, v in zip(truth.joints, truth.valid,
                                                                       strict=True)]
    rng = np.random.default_rng(seed)
    subjects = [SubjectAppearance.random(rng, s) for s in statures]
    room_seed = int(rng.integers(2**63))
    rays = [pixel_rays(cam) for cam in cameras]
    backgrounds = [room_background(cam, np.random.default_rng(room_seed), r)
                   for cam, r in zip(cameras, rays, strict=True)]
    shown = range(truth.n_people) if alone is None else [alone]

    def frames():
        steps = range(truth.n_frames)
        for t in tqdm(steps, desc="rendering", unit="frame", disable=not progress):
            poses = [truth.joints[p, t] for p in shown]
            yield [sensor_effects(render_people(poses, cam, [subjects[p] for p in shown], bg, r),
                                  rng)
                   for cam, bg, r in zip(cameras, backgrounds, rays, strict=True)]

    if alone is not None:
        return write_sequence(out, cameras, frames(), groundtruth=truth.person(alone), fps=fps,
                              image_format=image_format)
    path = write_sequence(out, cameras, frames(), fps=fps, image_format=image_format)
    truth.save(path / PEOPLE_TRUTH_FILE)
    return path
