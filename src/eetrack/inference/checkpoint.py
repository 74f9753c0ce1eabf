"""Checkpoints of a tracking run, so that an interrupted run can be resumed exactly.

Every ``every`` frames the tracker saves its whole state: the pose particles and their weights,
the random generator (its state), the limb filters of ``ee``, the outputs so far. The file is a
pickle written atomically (a temporary file renamed into place), so an interruption while saving
leaves the previous checkpoint. Resuming restores that state and goes on from the next frame:
the joints are bitwise those of an uninterrupted run with the same configuration and seed.

A checkpoint records a fingerprint of its run (the resolved configuration, the sequence folder,
the frames); resuming with anything else is refused. Checkpoints are eetrack's own files: read
only those you wrote (a pickle can run code when loaded).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Checkpoint", "CheckpointError", "checkpoint_beside", "run_fingerprint"]


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file."""


def run_fingerprint(configuration: dict, sequence: Path, frames) -> str:
    """A digest of what defines a run: its resolved configuration, sequence and frames."""
    text = json.dumps({"configuration": configuration, "sequence": str(Path(sequence).resolve()),
                       "frames": [int(t) for t in frames]}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class Checkpoint:
    """Where and how often a run saves its state.

    Attributes
    ----------
    path : Path
        The checkpoint file.
    fingerprint : str
        :func:`run_fingerprint` of the run.
    every : int
        Frames between two saves.
    resume : bool
        Continue from the file when it exists (else it is overwritten).
    """

    path: Path
    fingerprint: str
    every: int = 25
    resume: bool = False

    def __post_init__(self):
        if self.every < 1:
            raise ValueError(f"checkpoints every {self.every} frames: must be >= 1")

    def due(self, tracked: int) -> bool:
        """Whether to save after ``tracked`` frames."""
        return tracked % self.every == 0

    def save(self, state: dict) -> None:
        """Write the state (one pickle, so shared objects such as the generator stay shared)."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "wb") as f:
            pickle.dump({"fingerprint": self.fingerprint, "state": state}, f,
                        protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, self.path)

    def load(self) -> dict | None:
        """The saved state when resuming from an existing file, else None.

        Raises
        ------
        CheckpointError
            If the file is unreadable or belongs to another run.
        """
        if not (self.resume and self.path.is_file()):
            return None
        try:
            with open(self.path, "rb") as f:
                saved = pickle.load(f)
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError) as err:
            raise CheckpointError(f"{self.path}: unreadable checkpoint: {err}") from None
        if not isinstance(saved, dict) or saved.get("fingerprint") != self.fingerprint:
            raise CheckpointError(f"{self.path}: checkpoint of another run (configuration, "
                                  f"sequence or frames differ); start without --resume")
        return saved["state"]

    def remove(self) -> None:
        """Delete the file (after the run's outputs are written)."""
        self.path.unlink(missing_ok=True)


def checkpoint_beside(out: Path, configuration: dict, sequence: Path, frames,
                      resume: bool = False, every: int = 25) -> Checkpoint:
    """The checkpoint of a run whose output folder will be ``out``: ``.<out name>.checkpoint``.

    It lives beside the folder (which is written only at the end) and is removed once the
    outputs are complete.
    """
    out = Path(out)
    return Checkpoint(out.parent / f".{out.name}.checkpoint",
                      run_fingerprint(configuration, sequence, frames), every, resume)
