"""The state of a tracking run between two frames: what a checkpoint saves and restores by name.

:func:`eetrack.inference.tracker.track` keeps one :class:`RunState` and updates it every frame;
:meth:`RunState.to_checkpoint` and :meth:`RunState.from_checkpoint` turn it (with the random
generator's state and the limb filters' state, which live elsewhere) into the mapping of names
that :class:`eetrack.inference.checkpoint.Checkpoint` writes, so no entry is matched by position.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ["RunState"]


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

    @property
    def tracked(self) -> int:
        """Frames tracked so far (the start not counted)."""
        return len(self.poses) - 1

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
