"""The state of a tracking run between two frames, and what the run returns.

:class:`TrackResult` is the output of :func:`eetrack.inference.tracker.track`.

:func:`eetrack.inference.tracker.track` keeps one :class:`RunState` and updates it every frame;
:meth:`RunState.to_checkpoint` and :meth:`RunState.from_checkpoint` turn it (with the random
generator's state and the limb filters' state, which live elsewhere) into the mapping of names
that :class:`eetrack.inference.checkpoint.Checkpoint` writes, so no entry is matched by position.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from eetrack.geometry.body import BodyShape

__all__ = ["RunState", "TrackResult"]


@dataclass
class RunState:
    """A tracking run's state after its last tracked frame.

    Attributes
    ----------
    particles : ndarray of shape (P, D)
        The pose particles.
    logw : ndarray of shape (P,)
        Their log weights.
    poses : list of ndarray of shape (D,)
        The pose estimate of every frame so far (the first is the start).
    joints : list of ndarray of shape (15, 3)
        The output joints of every frame so far (fused with the limb filters for ``ee``).
    pose_joints : ndarray of shape (15, 3)
        The pose filter's own joints of the last frame.
    seconds, evaluations, limb_evaluations : list
        Per tracked frame: seconds, likelihood evaluations, those of the limb filters.
    health : list of float
        Per tracked frame, the disagreement with the triangulated keypoints (mm), where the run
        checks it.
    recovered : list of int
        The frames where the filter was restarted from the keypoints.
    limbs_restarted : list of int
        The frames where only some limbs were (:mod:`eetrack.inference.recovery`).
    limb_misses : dict of str to int
        For each limb far from the keypoints in the last tracked frame, for how many
        consecutive frames it has been (:func:`eetrack.inference.recovery.limbs_to_restart`).
    """

    particles: np.ndarray
    logw: np.ndarray
    poses: list
    joints: list
    pose_joints: np.ndarray
    seconds: list = field(default_factory=list)
    evaluations: list = field(default_factory=list)
    limb_evaluations: list = field(default_factory=list)
    health: list = field(default_factory=list)
    recovered: list = field(default_factory=list)
    limbs_restarted: list = field(default_factory=list)
    limb_misses: dict = field(default_factory=dict)

    @classmethod
    def at_start(cls, state: np.ndarray, joints: np.ndarray, particles: int) -> RunState:
        """A run before its first tracked frame.

        ``particles`` copies of the start ``state`` (D,), equally weighted; ``joints`` (15, 3)
        its joints.
        """
        return cls(np.repeat(state[None], particles, axis=0),
                   np.full(particles, -np.log(particles)), [state], [joints], joints)

    @property
    def tracked(self) -> int:
        """Frames tracked so far (the start not counted)."""
        return len(self.poses) - 1

    def after(self, backward: RunState) -> RunState:
        """The forward run preceded by ``backward``, a run back from the same start frame.

        Both start at the same pose; every list of the result is in frame order, the start
        frame's pose once (the particles are this run's).
        """
        def joined(name):
            return list(getattr(backward, name)[::-1]) + list(getattr(self, name))

        return RunState(self.particles, self.logw, backward.poses[:0:-1] + self.poses,
                        backward.joints[:0:-1] + self.joints, self.pose_joints,
                        joined("seconds"), joined("evaluations"), joined("limb_evaluations"),
                        joined("health"), sorted(backward.recovered + self.recovered),
                        sorted(backward.limbs_restarted + self.limbs_restarted),
                        self.limb_misses)

    def settled(self, again: RunState, start: int, frames: range) -> RunState:
        """The run with its first frames replaced by ``again``, a second pass back over them.

        ``again`` started at this run's frame ``n = len(again.poses) - 1`` (its pose) and
        tracked frames ``n - 1`` down to 0 (indices into ``frames``, the run's frames);
        ``start`` is the index of this run's start frame, which has no per-frame entries. The
        poses, joints, health and recovered frames of frames 0 to n - 1 become the second
        pass's; its seconds and evaluations are added to theirs (the start frame's to the entry
        after it), so that the per-frame costs sum to the run's.
        """
        n = len(again.poses) - 1
        entry = [f if f < start else max(f - 1, start) for f in range(n)]  # frame -> entry

        def added(name):
            out = list(getattr(self, name))
            for f, value in zip(range(n - 1, -1, -1), getattr(again, name), strict=True):
                out[entry[f]] = out[entry[f]] + value
            return out

        health = list(self.health)
        # empty where the run does not check its health
        for f, value in zip(range(n - 1, -1, -1), again.health, strict=False):
            if f != start:
                health[entry[f]] = value
        def replaced(name):
            return sorted([t for t in getattr(self, name) if t not in frames[:n]]
                          + getattr(again, name))

        return RunState(self.particles, self.logw, again.poses[:0:-1] + self.poses[n:],
                        again.joints[:0:-1] + self.joints[n:], self.pose_joints,
                        added("seconds"), added("evaluations"), added("limb_evaluations"),
                        health, replaced("recovered"), replaced("limbs_restarted"),
                        self.limb_misses)

    def to_checkpoint(self, rng: np.random.Generator, limbs) -> dict:
        """The mapping a checkpoint saves: every field, ``rng`` and the limb loop's state."""
        return {**{f.name: getattr(self, f.name) for f in fields(self)},
                "rng": rng.bit_generator.state, "limbs": limbs.state()}

    @classmethod
    def from_checkpoint(cls, saved: dict, rng: np.random.Generator, limbs) -> RunState:
        """The state of :meth:`to_checkpoint`; ``rng`` and ``limbs`` are restored in place."""
        state = cls(**{f.name: saved[f.name] for f in fields(cls)})
        rng.bit_generator.state = saved["rng"]  # in place: the limb filters share it
        limbs.restore(saved["limbs"])
        return state


@dataclass(frozen=True)
class TrackResult:
    """Output of :func:`track`.

    Attributes
    ----------
    frames : ndarray of shape (T,) int
        Sequence frame indices; the first is the initialisation frame.
    poses : ndarray of shape (T, D)
        Estimated states of the pose model (the 36-DOF pose for the random walk).
    joints : ndarray of shape (T, 15, 3)
        The output joints: the pose model's joints of ``poses``, or for ``ee`` with
        ``endeffectors.fuse`` those fused with the end-effectors (:mod:`eetrack.inference.fusion`).
    seconds_per_frame : ndarray of shape (T - 1,)
    evaluations_per_frame : ndarray of shape (T - 1,) int
        Image likelihood evaluations (particle x camera) per tracked frame, pose and limb
        filters together.
    limb_evaluations_per_frame : ndarray of shape (T - 1,) int
        The part of them spent by the limb filters (``ee``; zeros otherwise).
    shape : BodyShape
    foreground : {"median", "mask"} or None
        The foreground that gated the edges and fed the silhouette term (None: none).
    limbs : ndarray of shape (T, 4, 2, 3) or None
        ``ee``: the end-effector estimates (proximal and distal joint of l_forearm, r_forearm,
        l_shin, r_shin; row 0 is the initial pose's).
    swaps : dict of str to int
        ``ee``: left/right swaps resolved per limb pair.
    limbs_fused : ndarray of shape (T - 1, 4) bool or None
        ``ee`` with ``endeffectors.fuse``: the frames in which each limb's estimate entered the
        output (:func:`eetrack.inference.fusion.fuse_end_effectors`; False where it was too far
        from the pose or unseen).
    threads : int
        numba threads the run used (cores, for ``seconds_per_frame``).
    refinement : dict or None
        What the offline refinement of ``joints`` did (:func:`eetrack.inference.refine.
        refine_trajectory`'s ``info``); None when it did not run.
    particles : int
        Pose particles per layer of the run (:meth:`TrackConfig.particles_for`).
    recovered_frames, limb_restarted_frames : list of int
        The frames where the filter, or only some limbs of it, restarted from the keypoints
        (:mod:`eetrack.inference.recovery`).
    """

    frames: np.ndarray
    poses: np.ndarray
    joints: np.ndarray
    seconds_per_frame: np.ndarray
    evaluations_per_frame: np.ndarray
    limb_evaluations_per_frame: np.ndarray
    shape: BodyShape
    foreground: str | None
    limbs: np.ndarray | None = None
    swaps: dict = field(default_factory=dict)
    limbs_fused: np.ndarray | None = None
    start: dict = field(default_factory=dict)
    keypoints: dict | None = None
    health_mm: np.ndarray | None = None
    recovered_frames: list = field(default_factory=list)
    limb_restarted_frames: list = field(default_factory=list)
    threads: int = 1
    refinement: dict | None = None
    particles: int = 0
