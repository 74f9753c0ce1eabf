"""Ground truth of several people: ``groundtruth_people.npz`` of a sequence folder.

A sequence of one person keeps its ``groundtruth.npz`` (:class:`eetrack.io.sequence.GroundTruth`,
joints (T, 15, 3)). A sequence of several people (the renders of
:mod:`eetrack.synthetic.crowd`) holds instead ``groundtruth_people.npz`` with the arrays

- ``joints`` (P, T, 15, 3): each person's joints, metres, NaN in frames where the person is not
  in the scene;
- ``valid`` (P, T) bool: where ``joints`` is usable (optional, default: where it is finite);
- ``person_ids`` (P,) int: the people's identities (optional, default ``0 .. P-1``).

:meth:`PeopleTruth.person` gives one person's truth as a :class:`GroundTruth`, which is what
``eetrack evaluate`` scores a tracked person against.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.npzfile import read_arrays
from eetrack.io.safe_write import atomic_path
from eetrack.io.sequence import GroundTruth, SequenceError

__all__ = ["PEOPLE_TRUTH_FILE", "PeopleTruth"]

#: The file name of the ground truth of several people in a sequence folder.
PEOPLE_TRUTH_FILE = "groundtruth_people.npz"


@dataclass(frozen=True, eq=False)
class PeopleTruth:
    """Reference 3D joints of several people.

    Parameters
    ----------
    joints : ndarray of shape (P, T, 15, 3)
        Metres, :data:`eetrack.geometry.body.JOINT_NAMES` order; NaN where a person is absent.
    person_ids : ndarray of shape (P,) of int, optional
        Default ``0 .. P-1``; must be distinct.
    valid : ndarray of shape (P, T) of bool, optional
        Default: the frames where all of a person's joints are finite.
    """

    joints: np.ndarray
    person_ids: np.ndarray | None = None
    valid: np.ndarray | None = None

    def __post_init__(self):
        joints = np.array(self.joints, dtype=np.float64)
        if joints.ndim != 4 or joints.shape[2:] != (len(JOINT_NAMES), 3):
            raise ValueError(f"people's joints must have shape (P, T, 15, 3), got {joints.shape}")
        P, T = joints.shape[:2]
        ids = np.arange(P) if self.person_ids is None else np.asarray(self.person_ids)
        if ids.shape != (P,) or not np.issubdtype(ids.dtype, np.integer) or \
                len(set(ids.tolist())) != P:
            raise ValueError(f"person_ids must be {P} distinct integers, got {ids.tolist()}")
        finite = np.isfinite(joints).all(axis=(2, 3))
        valid = finite if self.valid is None else np.asarray(self.valid, dtype=bool) & finite
        if valid.shape != (P, T):
            raise ValueError(f"valid must have shape ({P}, {T}), got {valid.shape}")
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "person_ids", ids.astype(np.int64))
        object.__setattr__(self, "valid", valid)

    @property
    def n_people(self) -> int:
        """Number of people P."""
        return self.joints.shape[0]

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return self.joints.shape[1]

    def person(self, p: int) -> GroundTruth:
        """The truth of the ``p``-th person (an index, not an id) over all frames."""
        return GroundTruth(np.where(self.valid[p][:, None, None], self.joints[p], 0.0),
                           self.valid[p])

    @classmethod
    def load(cls, path) -> PeopleTruth:
        """Read ``groundtruth_people.npz``.

        Raises
        ------
        SequenceError
            Naming the file, if it is unreadable or malformed.
        """
        path = Path(path)
        arrays = read_arrays(path, SequenceError)
        if "joints" not in arrays:
            raise SequenceError(f"{path}: missing array 'joints' (found {sorted(arrays)})")
        try:
            return cls(arrays["joints"], arrays.get("person_ids"), arrays.get("valid"))
        except ValueError as err:
            raise SequenceError(f"{path}: {err}") from None

    def save(self, path) -> Path:
        """Write the file, joints to the nanometre as a sequence's ground truth."""
        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, joints=np.round(self.joints, 9), person_ids=self.person_ids,
                     valid=self.valid)
        return path
