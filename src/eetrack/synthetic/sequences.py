"""Synthetic multi-view sequences: the ellipsoid subject walking in a room, seen by a rig.

A 15-joint motion (a procedural gait of :mod:`eetrack.synthetic.gait`, or BVH mocap) drives the
subject of :mod:`eetrack.synthetic.subject`, rendered (:mod:`eetrack.synthetic.render`) over the
room of :mod:`eetrack.synthetic.room` into a HumanEva-like rig (:func:`default_cameras`) and
written as a sequence folder with the ground-truth joints
(:func:`eetrack.io.sequence.write_sequence`): :func:`synthesize` from a seed alone,
:func:`synthesize_from_mocap` from a BVH file, :func:`synthesize_from_joints` from any joints;
:func:`synthesize_once` renders a benchmark's sequence only where it is not there yet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from eetrack.geometry.body import JOINT_NAMES, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.io.sequence import GroundTruth, write_sequence
from eetrack.mocap.joints import load_mocap, split_at_jumps
from eetrack.shapes import check_shape
from eetrack.synthetic.gait import GaitParameters, walking_poses
from eetrack.synthetic.render import pixel_rays, render_frame, sensor_effects
from eetrack.synthetic.room import room_background
from eetrack.synthetic.subject import SubjectAppearance

__all__ = [
    "centre_walk",
    "default_cameras",
    "shifted_walk",
    "synthesize",
    "synthesize_from_joints",
    "synthesize_from_mocap",
    "synthesize_once",
]

#: Focal length of the default cameras for 640-pixel-wide images (HumanEva C1: fx ~ 765).
DEFAULT_FOCAL_PX = 760.0
#: HumanEva S1 C1 distortion (k1, k2, p1, p2, k3), see docs/humaneva-format.md section 9.
HUMANEVA_C1_DISTORTION = (-0.289415, 0.105962, -0.001358, 0.001130, 0.0)


def default_cameras(n_cameras: int = 3, distortion: bool = False,
                    size: tuple[int, int] = (640, 480)) -> list[Camera]:
    """A HumanEva-like rig around the capture volume.

    Cameras 4.9-5.0 m from the origin, 1.4-1.55 m high, looking at a point 0.85 m above the origin
    (the centre of the walked circle), focal 760 px for 640-pixel-wide images (scaled with the
    width). Three cameras are spread over 270 degrees of azimuth (0, 135, 270 plus 10 degrees),
    four or more evenly around the volume.

    Parameters
    ----------
    n_cameras : int
    distortion : bool
        Give the lenses HumanEva C1's radial and tangential distortion (slightly varied per
        camera) instead of none.
    size : tuple of int
        Image ``(width, height)``.

    Returns
    -------
    list of Camera
        Named ``C1``, ``C2``, ...
    """
    if n_cameras < 1:
        raise ValueError(f"n_cameras must be at least 1, got {n_cameras}")
    step_deg = 135.0 if n_cameras <= 3 else 360.0 / n_cameras
    focal_px = DEFAULT_FOCAL_PX * size[0] / 640.0
    cameras = []
    for k in range(n_cameras):
        azimuth = np.deg2rad(10.0 + k * step_deg)
        distance_m = (5.0, 4.9)[k % 2]
        height_m = (1.5, 1.45, 1.55, 1.4)[k % 4]
        eye = (distance_m * np.cos(azimuth), distance_m * np.sin(azimuth), height_m)
        dist = None
        if distortion:
            vary = 1.0 + 0.06 * ((k % 3) - 1)
            k1, k2, p1, p2, k3 = HUMANEVA_C1_DISTORTION
            dist = (k1 * vary, k2 * vary, p1 * (-1) ** k, p2, k3)
        cameras.append(Camera.look_at(f"C{k + 1}", size, focal_px, eye, (0.0, 0.0, 0.85),
                                      dist=dist))
    return cameras


def synthesize_from_joints(out, joints: np.ndarray, fps: float, cameras: list[Camera], seed: int,
                           stature_m: float | None = None, progress: bool = False,
                           image_format: str = "png",
                           camera_joints: np.ndarray | None = None) -> Path:
    """Render a 15-joint motion with the synthetic subject and write a sequence folder.

    Parameters
    ----------
    out : str or Path
        Sequence folder to create (must not exist or be empty).
    joints : ndarray of shape (T, 15, 3)
        Joint positions, metres, Z-up world, floor at z = 0 (docs/conventions.md order).
    fps : float
    cameras : list of Camera
    seed : int
        Draws the subject's appearance, the room and the sensor noise.
    stature_m : float, optional
        The subject's height; measured from the joints when omitted.
    progress : bool
        Show a progress bar.
    image_format : str
        ``png`` (default) or another format of :func:`eetrack.io.sequence.write_sequence`.
    camera_joints : ndarray of shape (C, T, 15, 3), optional
        What each camera sees, when it differs from ``joints`` (unsynchronised cameras,
        :func:`shifted_walk`); ``joints`` is then only the ground truth.

    Returns
    -------
    Path
        The sequence folder; sequence.toml's ``[body]`` holds only ``stature_m``.
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape(joints, ("T", len(JOINT_NAMES), 3), "joints")
    if not np.all(np.isfinite(joints)):
        raise ValueError("joints contain non-finite values")
    cameras = list(cameras)
    if not cameras:
        raise ValueError("synthesize_from_joints needs at least one camera")
    seen = (np.broadcast_to(joints, (len(cameras), *joints.shape)) if camera_joints is None
            else np.asarray(camera_joints, dtype=np.float64))
    if seen.shape != (len(cameras), *joints.shape):
        raise ValueError(f"camera_joints must have shape {(len(cameras), *joints.shape)}, "
                         f"got {seen.shape}")
    if stature_m is None:
        stature_m = BodyShape.from_joints(joints).stature_m
    rng = np.random.default_rng(seed)
    subject = SubjectAppearance.random(rng, stature_m)
    room_seed = int(rng.integers(2**63))
    rays = [pixel_rays(cam) for cam in cameras]
    backgrounds = [room_background(cam, np.random.default_rng(room_seed), r)
                   for cam, r in zip(cameras, rays, strict=True)]

    def frames():
        steps = range(joints.shape[0])
        if progress:
            steps = tqdm(steps, desc="rendering", unit="frame")
        for t in steps:
            yield [sensor_effects(render_frame(seen[c, t], cam, subject, bg, r), rng)
                   for c, (cam, bg, r) in enumerate(zip(cameras, backgrounds, rays,
                                                        strict=True))]

    groundtruth = GroundTruth(joints, np.ones(joints.shape[0], dtype=bool))
    return write_sequence(out, cameras, frames(), groundtruth=groundtruth, fps=fps,
                          body={"stature_m": round(float(stature_m), 4)},
                          image_format=image_format)


def synthesize(out, n_frames: int = 100, n_cameras: int = 3, seed: int = 0, fps: float = 60.0,
               distortion: bool = False, size: tuple[int, int] = (640, 480),
               progress: bool = False, style: str = "walk") -> Path:
    """A synthetic walking sequence, fully determined by the seed.

    The gait (:func:`eetrack.synthetic.gait.walking_poses`, in ``style``) and the subject's
    looks are drawn from ``np.random.default_rng(seed)``, rendered into
    :func:`default_cameras` and written with the ground-truth joints.

    Parameters
    ----------
    out : str or Path
        Sequence folder to create.
    n_frames, n_cameras, seed : int
    fps : float
    distortion : bool
        HumanEva-like lens distortion.
    size : tuple of int
        Image ``(width, height)``.
    progress : bool
    style : str
        A gait style of :data:`eetrack.synthetic.gait.STYLES`.

    Returns
    -------
    Path
    """
    rng = np.random.default_rng(seed)
    params = GaitParameters.random(rng).styled(style)
    poses, shape = walking_poses(params, n_frames, fps, rng)
    joints = forward_kinematics(poses, shape)
    cameras = default_cameras(n_cameras, distortion=distortion, size=size)
    return synthesize_from_joints(out, joints, fps, cameras, seed=int(rng.integers(2**63)),
                                  stature_m=params.stature_m, progress=progress)


def shifted_walk(n_frames: int, offsets, seed: int = 0, fps: float = 60.0,
                 oversample: int = 4, margin: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """A procedural walk as unsynchronised cameras see it (docs/sync.md's sign).

    The walk is drawn at ``oversample`` times the frame rate; camera c's own frame k is the
    reference camera's frame ``k + offsets[c]``, so fractional offsets in steps of
    ``1 / oversample`` frame are exact.

    Parameters
    ----------
    n_frames : int
    offsets : sequence of float of length C
        Frames, multiples of ``1 / oversample``.
    seed : int
    fps : float
    oversample : int
    margin : int, optional
        Frames of the walk before the reference's first frame (and after its last), at least
        the largest offset (the default): the same margin gives the same reference joints
        whatever the offsets.

    Returns
    -------
    reference : ndarray of shape (T, 15, 3)
        The joints at the reference camera's frames (the ground truth).
    camera_joints : ndarray of shape (C, T, 15, 3)
        The joints at each camera's own frames.
    stature_m : float
    """
    offsets = np.asarray(offsets, dtype=np.float64)
    steps = offsets * oversample
    if not np.allclose(steps, np.round(steps), atol=1e-9):
        raise ValueError(f"offsets {offsets.tolist()} are not multiples of 1/{oversample} frame")
    needed = int(np.ceil(np.abs(offsets).max(initial=0.0)))
    margin = needed if margin is None else margin
    if margin < needed:
        raise ValueError(f"margin {margin} is below the largest offset {needed}")
    rng = np.random.default_rng(seed)
    params = GaitParameters.random(rng)
    poses, shape = walking_poses(params, (n_frames + 2 * margin) * oversample, fps * oversample,
                                 rng)
    fine = forward_kinematics(poses, shape)
    own = np.arange(n_frames) + margin
    reference = fine[own * oversample]
    camera_joints = np.stack([fine[own * oversample + int(round(s))] for s in steps])
    return reference, camera_joints, params.stature_m


def centre_walk(joints: np.ndarray, fps: float, radius_m: float = 1.3) -> np.ndarray:
    """A mocap walk moved into the capture volume of :func:`default_cameras`.

    The longest piece without discontinuities (:func:`eetrack.mocap.joints.split_at_jumps`) is
    shifted horizontally so that the middle of its pelvis path lies at the origin, then cut to the
    longest run of frames whose pelvis stays within ``radius_m`` of the origin (the default
    cameras see the whole body there; a 4 m straight walk keeps its middle 2.6 m).

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        Metres, Z up, floor at z = 0.
    fps : float
    radius_m : float

    Returns
    -------
    ndarray of shape (T', 15, 3)
    """
    piece = max(split_at_jumps(joints, fps), key=len)
    pelvis = piece[:, JOINT_NAMES.index("pelvis"), :2]
    centre = 0.5 * (pelvis.min(axis=0) + pelvis.max(axis=0))
    moved = piece - np.array([centre[0], centre[1], 0.0])
    inside = np.linalg.norm(pelvis - centre, axis=1) <= radius_m
    edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(int), [0]])))
    starts, stops = edges[::2], edges[1::2]
    if len(starts) == 0 or (stops - starts).max() < 2:
        raise ValueError(f"the motion never comes within {radius_m} m of its path's centre")
    best = int(np.argmax(stops - starts))
    return moved[starts[best]:stops[best]]


def synthesize_from_mocap(out, motion, n_frames: int | None = None, n_cameras: int = 3,
                          seed: int = 0, fps: float = 60.0, distortion: bool = False,
                          size: tuple[int, int] = (640, 480), joint_map=None,
                          progress: bool = False) -> Path:
    """A synthetic sequence driven by a BVH file (``eetrack synth --motion FILE.bvh``).

    The mocap is read as 15 joints (:func:`eetrack.mocap.joints.load_mocap`, feet put on the
    floor), resampled to ``fps``, moved into the capture volume (:func:`centre_walk`) and rendered
    with the synthetic subject, room and cameras of :func:`synthesize`.

    Parameters
    ----------
    motion : str or Path
        A ``.bvh`` file.
    n_frames : int, optional
        Keep at most this many frames (default: all that stay in the capture volume).
    joint_map : str or Path, optional
        A joint map TOML for skeletons with unknown joint names.
    """
    clip = load_mocap(motion, joint_map=joint_map, fps=fps, floor=True)
    joints = centre_walk(clip.joints, clip.fps)[:n_frames]
    cameras = default_cameras(n_cameras, distortion=distortion, size=size)
    return synthesize_from_joints(out, joints, clip.fps, cameras, seed=seed, progress=progress)


def synthesize_once(out, motion=None, n_frames: int | None = 100, **options) -> Path:
    """``out`` rendered by :func:`synthesize` (``motion`` None) or :func:`synthesize_from_mocap`.

    Nothing is rendered where ``out`` already holds a sequence (its ``groundtruth.npz``): the
    benchmarks and experiments render each of their sequences once. The folder is written whole
    or not at all (:func:`eetrack.io.sequence.write_sequence`).

    Parameters
    ----------
    out : str or Path
    motion : str or Path, optional
        A BVH file; None: a procedural gait of the seed.
    n_frames : int or None
        Frames (None with ``motion``: all that stay in view).
    **options
        ``n_cameras``, ``seed``, ``distortion``, ``size``, ``progress``, as both functions take
        (and ``style``, :func:`synthesize` only).

    Returns
    -------
    Path
    """
    out = Path(out)
    if (out / "groundtruth.npz").is_file():
        return out
    if motion is None:
        return synthesize(out, n_frames=n_frames, **options)
    return synthesize_from_mocap(out, motion, n_frames=n_frames, **options)
