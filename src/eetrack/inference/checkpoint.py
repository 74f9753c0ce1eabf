"""Checkpoints of a tracking run, so that an interrupted run can be resumed exactly.

Every ``every`` frames the tracker saves its whole state: the pose particles and their weights,
the random generator's state, the limb filters of ``ee``, the outputs so far. Resuming restores
that state and goes on from the next frame: the joints are bitwise those of an uninterrupted run
with the same configuration and seed.

Format. A checkpoint cannot run code when it is read: it is an ``.npz`` archive of plain arrays
read with ``allow_pickle=False`` (:func:`eetrack.io.npzfile.read_arrays`, which also checks every
array's declared size against the file before allocating it), whose array ``state`` is a JSON
text: the structure of the state (dicts, lists, numbers, strings, and references to the other
arrays; a numpy scalar is a 0-d array, so its type survives) and the generator's
``bit_generator.state``. It is written atomically through a temporary file created exclusively
(:func:`eetrack.io.safe_write.atomic_path`): an interruption while saving leaves the previous
checkpoint, and a planted file or link of that name is never written through; a checkpoint that
is a link is not read.

Fingerprint. A checkpoint records what defines its run (:func:`run_fingerprint`): the resolved
configuration, the frames, and the content of the inputs: the calibration, ``sequence.toml``,
the ground truth and the sequence's keypoints (digests of the files), the image or video files
(their names, sizes and modification times) and the ``--keypoints`` given. Resuming with any of
them changed is refused by a line that names what differs.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eetrack.io.keypoints import KEYPOINTS_FILE
from eetrack.io.npzfile import read_arrays
from eetrack.io.safe_write import WriteError, atomic_path, check_target

__all__ = ["Checkpoint", "CheckpointError", "checkpoint_beside", "checkpoint_path",
           "run_fingerprint"]

#: what each part of a fingerprint is, for the refusal
PARTS = {"configuration": "the configuration", "frames": "the frames",
         "calibration": "the calibration (calibration.toml)", "settings": "sequence.toml",
         "groundtruth": "the ground truth (groundtruth.npz)",
         "sequence_keypoints": "the sequence's keypoints2d.npz",
         "frame_files": "the images or videos", "keypoints": "--keypoints"}
#: the sequence folder's files hashed whole, by fingerprint part
HASHED = {"calibration": "calibration.toml", "settings": "sequence.toml",
          "groundtruth": "groundtruth.npz"}


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file."""


def _digest(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


def _file_digest(path: Path) -> str | None:
    """The SHA-256 of a file's bytes, or of a folder's files (names and bytes), or None."""
    if path.is_file():
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    if path.is_dir():
        return _digest({str(p.relative_to(path)): _file_digest(p)
                        for p in sorted(path.rglob("*")) if p.is_file()})
    return None


def _frame_files(sequence: Path) -> str:
    """A digest of the names, sizes and times of the image or video files (nothing decoded)."""
    entries = []
    for folder in (sequence / "images", sequence / "videos"):
        for p in sorted(folder.rglob("*")) if folder.is_dir() else ():
            st = p.stat()
            entries.append((str(p.relative_to(sequence)), st.st_size, st.st_mtime_ns))
    return _digest(entries)


def _keypoints_digest(path: Path, frames: range | None) -> str | None:
    """A ``keypoints2d.npz``'s digest: its bytes', or with ``frames`` its arrays' over them.

    What a later detection of other frames adds to the file leaves the digest unchanged.
    """
    if frames is None or not path.is_file():
        return _file_digest(path)
    try:
        arrays = read_arrays(path, ValueError)
    except ValueError:
        return _file_digest(path)
    h = hashlib.sha256()
    for key in sorted(set(arrays) - {"detected"}):  # the run's frames are detected before it
        part = arrays[key] if arrays[key].ndim == 0 else arrays[key][frames.start:frames.stop]
        h.update(key.encode() + str(part.dtype).encode() + np.ascontiguousarray(part).tobytes())
    return h.hexdigest()


def run_fingerprint(configuration: dict, sequence: Path, frames, keypoints=None,
                    keypoint_frames: range | None = None) -> dict:
    """What defines a run, part by part (:data:`PARTS`): digests of its settings and inputs.

    Parameters
    ----------
    configuration : dict
        The resolved configuration (:func:`eetrack.config.configfile.to_dict`).
    sequence : Path
        The sequence folder.
    frames : iterable of int
    keypoints : str or Path, optional
        The ``--keypoints`` file or OpenPose folder.
    keypoint_frames : range, optional
        The frames of the sequence's ``keypoints2d.npz`` the run reads: only those count
        (another run may detect other frames into it); default the whole file.

    Returns
    -------
    dict of str to str or None
        One digest per part; None where the input is absent.
    """
    sequence = Path(sequence)
    parts = {"configuration": _digest(configuration), "frames": _digest([int(t) for t in frames]),
             "frame_files": _frame_files(sequence),
             "keypoints": None if keypoints is None else _file_digest(Path(keypoints))}
    parts.update({part: _file_digest(sequence / name) for part, name in HASHED.items()})
    parts["sequence_keypoints"] = _keypoints_digest(sequence / KEYPOINTS_FILE, keypoint_frames)
    return parts


def _differences(saved, current) -> str:
    """What differs between two fingerprints, in words."""
    if not (isinstance(saved, dict) and isinstance(current, dict)):
        return "the configuration, sequence or frames differ"
    differ = [PARTS.get(k, k) for k in current if saved.get(k) != current[k]]
    return (", ".join(differ) or "its fingerprint") + (" differ" if len(differ) != 1 else
                                                        " differs")


def _encode(value, arrays: dict):
    """The JSON node of a state value; arrays (and numpy scalars) go to ``arrays``."""
    if isinstance(value, np.ndarray | np.generic):
        if np.asarray(value).dtype.hasobject:
            raise TypeError("a checkpoint holds no object arrays")
        key = f"a{len(arrays)}"
        arrays[key] = np.asarray(value)
        return {"array": key, "scalar": isinstance(value, np.generic)}
    if isinstance(value, bool | int | float | str) or value is None:
        return {"value": value}
    if isinstance(value, list | tuple):
        return {"list" if isinstance(value, list) else "tuple": [_encode(v, arrays)
                                                                 for v in value]}
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {"dict": {k: _encode(v, arrays) for k, v in value.items()}}
    raise TypeError(f"a checkpoint cannot hold a {type(value).__name__}")


def _decode(node, arrays: dict):
    """The value of a JSON node of :func:`_encode`."""
    if not isinstance(node, dict) or len(node) not in (1, 2):
        raise ValueError(f"unexpected node {str(node)[:40]}")
    if "array" in node:
        array = arrays[node["array"]]
        return array[()] if node.get("scalar") else array
    if "value" in node:
        return node["value"]
    if "list" in node:
        return [_decode(v, arrays) for v in node["list"]]
    if "tuple" in node:
        return tuple(_decode(v, arrays) for v in node["tuple"])
    return {k: _decode(v, arrays) for k, v in node["dict"].items()}


@dataclass(frozen=True)
class Checkpoint:
    """Where and how often a run saves its state.

    Attributes
    ----------
    path : Path
        The checkpoint file.
    fingerprint : dict or str
        :func:`run_fingerprint` of the run.
    every : int
        Frames between two saves.
    resume : bool
        Continue from the file when it exists (else it is overwritten).
    """

    path: Path
    fingerprint: dict | str
    every: int = 25
    resume: bool = False

    def __post_init__(self):
        if self.every < 1:
            raise ValueError(f"checkpoints every {self.every} frames: must be >= 1")

    def due(self, tracked: int) -> bool:
        """Whether to save after ``tracked`` frames."""
        return tracked % self.every == 0

    def save(self, state: dict) -> None:
        """Write the state: arrays plus a JSON text of its structure (module docstring)."""
        arrays: dict = {}
        node = _encode(state, arrays)
        text = json.dumps({"format": 1, "fingerprint": self.fingerprint, "state": node})
        with atomic_path(self.path) as tmp, open(tmp, "wb") as f:
            np.savez(f, state=np.array(text), **arrays)

    def load(self) -> dict | None:
        """The saved state when resuming from an existing file, else None.

        Raises
        ------
        CheckpointError
            If the file is a link, unreadable, not a checkpoint or belongs to another run
            (the message says what differs).
        """
        if not (self.resume and (self.path.is_file() or self.path.is_symlink())):
            return None
        if self.path.is_symlink():
            raise CheckpointError(f"{self.path}: is a symbolic link, not a checkpoint eetrack "
                                  "wrote; remove it or start without --resume")
        try:
            arrays = read_arrays(self.path, CheckpointError)
        except CheckpointError as err:
            raise CheckpointError(f"unreadable checkpoint: {err}; start without --resume"
                                  ) from None
        try:
            saved = json.loads(str(arrays.pop("state")))
            fingerprint = saved["fingerprint"]
        except (KeyError, ValueError, TypeError, RecursionError):
            raise CheckpointError(f"{self.path}: unreadable checkpoint: not one of eetrack's "
                                  "(no state); start without --resume") from None
        if fingerprint != self.fingerprint:
            raise CheckpointError(f"{self.path}: checkpoint of another run: "
                                  f"{_differences(fingerprint, self.fingerprint)}; start "
                                  "without --resume")
        try:
            return _decode(saved["state"], arrays)
        except (KeyError, ValueError, TypeError, RecursionError) as err:
            raise CheckpointError(f"{self.path}: unreadable checkpoint: {err}") from None

    def remove(self) -> None:
        """Delete the file (after the run's outputs are written)."""
        self.path.unlink(missing_ok=True)


def checkpoint_path(out: str | Path) -> Path:
    """Where the checkpoint of a run into the output folder ``out`` lives, beside it."""
    out = Path(out)
    return out.parent / f".{out.name}.checkpoint"


def checkpoint_beside(out: Path, configuration: dict, sequence: Path, frames,
                      resume: bool = False, every: int = 25, keypoints=None,
                      keypoint_frames: range | None = None) -> Checkpoint:
    """The checkpoint of a run whose output folder will be ``out``: ``.<out name>.checkpoint``.

    It lives beside the folder (which is written only at the end) and is removed once the
    outputs are complete. It is checked here, before any tracking: a name that does not fit the
    file system, a link or an unwritable folder is refused at once.

    Parameters
    ----------
    out : Path
    configuration : dict
    sequence : Path
    frames : iterable of int
    resume : bool
    every : int
    keypoints : str or Path, optional
        The ``--keypoints`` of the run (part of its fingerprint).
    keypoint_frames : range, optional
        As in :func:`run_fingerprint`.

    Raises
    ------
    CheckpointError
        If the checkpoint cannot be written there.
    """
    path = checkpoint_path(out)
    try:
        check_target(path)
    except WriteError as err:
        raise CheckpointError(f"the checkpoint {err}") from None
    if not resume and os.path.lexists(path) and not path.is_file():
        raise CheckpointError(f"{path}: not a checkpoint file; remove it")
    return Checkpoint(path, run_fingerprint(configuration, sequence, frames, keypoints,
                                            keypoint_frames), every, resume)
