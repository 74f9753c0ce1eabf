"""The tracked skeleton as a BVH file: fixed segment lengths, per-frame joint rotations.

Hierarchy (BVH joint names; each joint sits at the eetrack joint in brackets and its rotation
turns the bone to the next joint)::

    pelvis [pelvis]  ROOT, 6 channels
      spine [pelvis]        -> thorax [thorax]     -> End Site [head]
                            -> l_clavicle [thorax] -> l_shoulder -> l_elbow -> End Site [l_wrist]
                            -> r_clavicle [thorax] -> r_shoulder -> r_elbow -> End Site [r_wrist]
      l_hip [l_hip]         -> l_knee              -> End Site [l_ankle]
      r_hip [r_hip]         -> r_knee              -> End Site [r_ankle]

``spine`` and the clavicles have a zero offset (they share their parent's position): the pelvis
turns the hips, ``spine`` the torso and the clavicles the shoulders independently, so that every
bone can point where the tracked joints say. The offsets are the rest pose of
:mod:`eetrack.geometry.body` (standing, facing +x, arms down) with the subject's segment lengths
(:class:`eetrack.geometry.body.BodyShape`): ``l_hip`` at ``+hip_width / 2`` to the left of the
pelvis, ``thorax`` ``torso`` above it, ``l_shoulder`` ``l_clavicle`` to the left of the thorax,
elbows, wrists, knees and ankles below their parents. Bones keep these lengths in every frame,
which the tracker's poses do; where tracked bones change length the file's joints differ from the
tracked ones by that change (:func:`write_skeleton_bvh` returns the largest difference).

Rotations (the twist convention). A bone's direction does not fix its twist, so:

- ``pelvis`` (root): y along the hip line (r_hip -> l_hip), z the pelvis -> thorax direction made
  perpendicular to it, x = y x z (forward);
- ``spine``: z along pelvis -> thorax, y the shoulder line (r_shoulder -> l_shoulder) made
  perpendicular to it (the torso's twist is that of the shoulders);
- every other joint: the swing, the shortest-arc rotation taking the bone's rest direction to its
  tracked direction in the parent's frame, i.e. zero twist relative to the parent (a bone nearly
  opposite to its rest direction, an arm raised overhead, is first given a half turn about a fixed
  axis perpendicular to the rest direction).

Axes, units, channels. BVH is Y up: ``(X, Y, Z)_bvh = (x, z, -y)_world``, the inverse of the
conversion eetrack applies to Y-up files (``up_axis = "y"``, :mod:`eetrack.mocap.joints`), so
:func:`eetrack.mocap.joints.load_mocap` reads the file back into eetrack's world. Lengths are in
centimetres. The root has ``Xposition Yposition Zposition Zrotation Xrotation Yrotation``, the
other joints ``Zrotation Xrotation Yrotation`` (ZXY, the Biovision order): degrees, applied in the
listed order as intrinsic rotations, ``R = Rz Rx Ry`` (:mod:`eetrack.mocap.bvh`). The root's
``OFFSET`` is 0, so its position channels are its position whether a reader adds them to the
offset (Biovision) or replaces it (Blender). Every angle is unwrapped over time (no 360 degree
jumps). ``Frame Time`` is ``1 / fps``.

Blender (File > Import > Motion Capture (.bvh)): the importer reads each ``OFFSET`` and
``CHANNELS`` list and applies the rotations in the listed order (it keys Euler angles of the
reversed order, ``YXZ`` in Blender's notation, which is the same rotation); with its defaults
(Forward -Z, Up Y) it maps ``(X, Y, Z)_bvh`` to ``(X, -Z, Y)``, which is eetrack's Z-up world
again. Set its Scale to 0.01 for metres. Blender makes a bone from each joint to its child, so
``spine`` is the torso, ``thorax`` the neck and head, ``l_shoulder`` the upper arm.

Frames not tracked (a non-finite joint) hold the last tracked pose (the first tracked one before
it): BVH has no missing values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.safe_write import atomic_path
from eetrack.io.sequence import ZUP_FROM_YUP
from eetrack.mocap.bvh import read_bvh
from eetrack.shapes import check_shape

__all__ = ["BVH_JOINTS", "write_skeleton_bvh"]

#: (X, Y, Z)_bvh = BVH_FROM_WORLD @ (x, y, z)_world
BVH_FROM_WORLD = ZUP_FROM_YUP.T
CM_PER_M = 100.0
_ROOT_CHANNELS = "Xposition Yposition Zposition Zrotation Xrotation Yrotation"
_CHANNELS = "Zrotation Xrotation Yrotation"
_UP, _DOWN = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)


def _joint_table() -> tuple:
    """(name, parent, eetrack joint it sits at, offset in the body frame as (length, unit))."""
    table = [("pelvis", None, "pelvis", (None, (0.0, 0.0, 0.0))),
             ("spine", "pelvis", "pelvis", (None, (0.0, 0.0, 0.0))),
             ("thorax", "spine", "thorax", ("torso", _UP))]
    for side, lat in (("l", 1.0), ("r", -1.0)):
        table += [(f"{side}_clavicle", "spine", "thorax", ("torso", _UP)),
                  (f"{side}_shoulder", f"{side}_clavicle", f"{side}_shoulder",
                   (f"{side}_clavicle", (0.0, lat, 0.0))),
                  (f"{side}_elbow", f"{side}_shoulder", f"{side}_elbow",
                   (f"{side}_upperarm", _DOWN))]
    for side, lat in (("l", 1.0), ("r", -1.0)):
        table += [(f"{side}_hip", "pelvis", f"{side}_hip", ("hip_width", (0.0, 0.5 * lat, 0.0))),
                  (f"{side}_knee", f"{side}_hip", f"{side}_knee", (f"{side}_thigh", _DOWN))]
    return tuple(table)


#: the BVH joints in the hierarchy's depth-first order (the file's): (name, parent, eetrack joint
#: at its position, offset rule)
BVH_JOINTS = _joint_table()
#: End Sites: BVH joint -> (the eetrack joint at the site, offset rule)
END_SITES = {"thorax": ("head", ("head", _UP)),
             **{f"{s}_elbow": (f"{s}_wrist", (f"{s}_forearm", _DOWN)) for s in "lr"},
             **{f"{s}_knee": (f"{s}_ankle", (f"{s}_shin", _DOWN)) for s in "lr"}}


def _offset(rule, lengths: dict[str, float]) -> np.ndarray:
    """A body-frame offset (metres) of a (length name or None, unit vector) rule."""
    name, unit = rule
    return np.asarray(unit) * (0.0 if name is None else lengths[name])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(primary: np.ndarray, secondary: np.ndarray, axis: int) -> np.ndarray:
    """Rotations (T, 3, 3) whose column ``axis`` (1: y, 2: z) is ``primary``'s direction.

    The other of y and z is ``secondary`` made perpendicular to it (any perpendicular where the
    two are parallel); x = y x z.
    """
    p = _unit(primary)
    s = secondary - np.sum(secondary * p, axis=-1, keepdims=True) * p
    fallback = np.cross(p, np.eye(3)[np.argmin(np.abs(p), axis=-1)])
    s = _unit(np.where(np.linalg.norm(s, axis=-1, keepdims=True) > 1e-9, s, fallback))
    y, z = (p, s) if axis == 1 else (s, p)
    return np.stack([np.cross(y, z), y, z], axis=-1)


def _swing(rest: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Shortest-arc rotations (T, 3, 3) taking the unit vector ``rest`` (3,) to ``target`` (T, 3).

    Nearly opposite targets are reached by a half turn about an axis perpendicular to ``rest``
    followed by the (then short) arc from ``-rest``.
    """
    target = _unit(target)
    flip = target @ rest < -0.999
    start = np.where(flip[:, None], -rest, rest)
    v, c = np.cross(start, target), np.sum(start * target, axis=-1)
    vx = np.zeros((target.shape[0], 3, 3))
    vx[:, 0, 1], vx[:, 0, 2], vx[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    vx -= vx.transpose(0, 2, 1)
    arc = np.eye(3) + vx + vx @ vx / (1.0 + c)[:, None, None]
    axis = _unit(np.cross(rest, np.eye(3)[np.argmin(np.abs(rest))]))
    half_turn = 2.0 * np.outer(axis, axis) - np.eye(3)
    return np.where(flip[:, None, None], arc @ half_turn, arc)


def _euler_zxy_deg(R: np.ndarray) -> np.ndarray:
    """Angles (T, 3) in degrees, (z, x, y), with ``R = Rz(z) Rx(x) Ry(y)``, unwrapped over T."""
    x = np.arcsin(np.clip(R[:, 2, 1], -1.0, 1.0))
    locked = np.abs(R[:, 2, 1]) > 1.0 - 1e-12  # gimbal lock: put the whole turn on z
    z = np.where(locked, np.arctan2(R[:, 1, 0], R[:, 0, 0]), np.arctan2(-R[:, 0, 1], R[:, 1, 1]))
    y = np.where(locked, 0.0, np.arctan2(-R[:, 2, 0], R[:, 2, 2]))
    return np.rad2deg(np.unwrap(np.stack([z, x, y], axis=-1), axis=0))


def _aim(name: str) -> tuple[str, tuple]:
    """The eetrack joint a BVH joint's rotation turns its bone to, and that bone's offset rule."""
    if name in END_SITES:
        return END_SITES[name]
    return next((site, rule) for _, parent, site, rule in BVH_JOINTS if parent == name)


def skeleton_motion(joints: np.ndarray) -> np.ndarray:
    """The BVH channels of tracked joints: root position (cm) and every joint's ZXY angles.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        Finite joint positions, metres, Z-up world.

    Returns
    -------
    ndarray of shape (T, 6 + 3 * (len(BVH_JOINTS) - 1))
        One motion line per frame, in the file's channel order: that of :data:`BVH_JOINTS`, which
        is the depth-first order of the hierarchy.
    """
    at = {name: joints[:, JOINT_NAMES.index(name)] for name in JOINT_NAMES}
    world: dict[str, np.ndarray] = {}  # each BVH joint's rotation in the world, (T, 3, 3)
    columns = [CM_PER_M * at["pelvis"] @ BVH_FROM_WORLD.T]
    for name, parent, site, _ in BVH_JOINTS:
        if name == "pelvis":
            G = _frame(at["l_hip"] - at["r_hip"], at["thorax"] - at["pelvis"], axis=1)
        elif name == "spine":
            G = _frame(at["thorax"] - at["pelvis"], at["l_shoulder"] - at["r_shoulder"], axis=2)
        else:
            target, (_, rest) = _aim(name)
            direction = np.einsum("tba,tb->ta", world[parent], at[target] - at[site])
            G = world[parent] @ _swing(np.asarray(rest), direction)
        world[name] = G
        local = G if parent is None else world[parent].transpose(0, 2, 1) @ G
        columns.append(_euler_zxy_deg(BVH_FROM_WORLD @ local @ BVH_FROM_WORLD.T))
    return np.concatenate(columns, axis=1)


def _hierarchy(lengths: dict[str, float]) -> list[str]:
    """The HIERARCHY lines of :data:`BVH_JOINTS` with offsets in centimetres, BVH axes."""
    def vector(rule) -> str:
        return " ".join(f"{v:.6f}" for v in CM_PER_M * BVH_FROM_WORLD @ _offset(rule, lengths))

    def block(name: str, depth: int) -> list[str]:
        pad = "\t" * depth
        parent, rule = next((p, r) for n, p, _, r in BVH_JOINTS if n == name)
        head = "ROOT" if parent is None else "JOINT"
        channels = f"6 {_ROOT_CHANNELS}" if parent is None else f"3 {_CHANNELS}"
        lines = [f"{pad}{head} {name}", f"{pad}{{", f"{pad}\tOFFSET {vector(rule)}",
                 f"{pad}\tCHANNELS {channels}"]
        for child in (n for n, p, _, _ in BVH_JOINTS if p == name):
            lines += block(child, depth + 1)
        if name in END_SITES:
            lines += [f"{pad}\tEnd Site", f"{pad}\t{{",
                      f"{pad}\t\tOFFSET {vector(END_SITES[name][1])}", f"{pad}\t}}"]
        return [*lines, f"{pad}}}"]

    return ["HIERARCHY", *block("pelvis", 0)]


def write_skeleton_bvh(path, joints: np.ndarray, fps: float, lengths: dict[str, float]) -> float:
    """Write tracked joints as a BVH animation of the skeleton (module docstring).

    Parameters
    ----------
    path : str or Path
    joints : ndarray of shape (T, 15, 3)
        Metres, Z-up world; frames with a non-finite joint hold the last tracked pose.
    fps : float
        Frames per second (``Frame Time = 1 / fps``).
    lengths : dict of str to float
        The segment lengths of :class:`eetrack.geometry.body.BodyShape`, metres.

    Returns
    -------
    float
        The largest distance (metres) between a joint of the written file's forward kinematics
        (read back with :func:`eetrack.mocap.bvh.read_bvh`) and the tracked joint, over the tracked
        frames.
    """
    path = Path(path)
    joints = np.asarray(joints, dtype=np.float64)
    check_shape(joints, ("T", len(JOINT_NAMES), 3), "joints", where=str(path))
    if not 0 < fps < np.inf:
        raise ValueError(f"{path}: fps must be positive, got {fps}")
    tracked = np.isfinite(joints).all(axis=(1, 2))
    if not tracked.any():
        raise ValueError(f"{path}: no tracked frame to write (every frame has a missing joint)")
    rows = np.arange(tracked.size)
    held = np.maximum.accumulate(np.where(tracked, rows, -1))
    held = np.where(held < 0, rows[tracked][0], held)  # before the first tracked frame: the first
    motion = skeleton_motion(joints[tracked])[np.searchsorted(rows[tracked], held)]
    lines = [*_hierarchy(lengths), "MOTION", f"Frames: {motion.shape[0]}",
             f"Frame Time: {1.0 / fps:.10f}"]
    lines += [" ".join(f"{v:.6f}" for v in row)  # rounded first: no "-0.000000"
              for row in (np.round(motion, 6) + 0.0).tolist()]
    with atomic_path(path) as tmp:  # read back before it is put in place
        tmp.write_text("\n".join(lines) + "\n", encoding="ascii")
        bvh = read_bvh(tmp)
    positions = bvh.world_positions(np.flatnonzero(tracked)) / CM_PER_M @ BVH_FROM_WORLD
    at = {}  # eetrack joint -> the first BVH joint (or end site) at it
    for name, _, site, _ in BVH_JOINTS:
        at.setdefault(site, name)
    at.update({joint: f"{name}_end" for name, (joint, _) in END_SITES.items()})
    order = [bvh.index(at[joint]) for joint in JOINT_NAMES]
    return float(np.max(np.linalg.norm(positions[:, order] - joints[tracked], axis=-1)))
