"""BVH (Biovision hierarchy) motion files: a reader for any hierarchy, batched forward kinematics.

A BVH file has two parts. ``HIERARCHY`` is a tree of ``ROOT`` / ``JOINT`` blocks, each with an
``OFFSET`` (its position in the parent's frame) and a ``CHANNELS`` list, and ``End Site`` blocks
(leaves with an offset only). ``MOTION`` gives ``Frames: T``, ``Frame Time: dt`` (seconds) and T
lines of numbers: the channels of all joints, in the order the joints appear in the hierarchy.

Forward kinematics, for joint j with parent p, in frame t::

    R_j = R_p @ R_first @ R_second @ R_third      (the rotation channels in their listed order,
                                                   degrees in the file, applied intrinsically)
    x_j = x_p + R_p @ t_j

where the local translation ``t_j`` is the joint's ``OFFSET`` plus its position channels
(``Xposition`` ...), if it has any: the Biovision definition, which the CMU conversions in
``shared/data/mocap/cmu-walks`` follow (a root ``OFFSET 0 105.2 0`` and ``Yposition`` near 0). Some
exporters (Blender) write instead the whole local translation in the position channels; read those
with ``translation="replace"``. Positions stay in the file's units and axes;
:mod:`eetrack.mocap.joints` converts them to metres and Z up.

End sites become joints named ``<parent>_end`` with no channels, so their world positions (often the
top of the head, the finger tips or the toes) come out of the same forward kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eetrack.geometry.body import rot_x, rot_y, rot_z

__all__ = ["CHANNEL_NAMES", "Bvh", "BvhError", "read_bvh"]

#: The channel names a BVH file may use, in any order.
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_ROTATIONS = {"Xrotation": rot_x, "Yrotation": rot_y, "Zrotation": rot_z}
_AXIS = {"X": 0, "Y": 1, "Z": 2}
_TRANSLATIONS = ("add", "replace")


class BvhError(ValueError):
    """A BVH file that cannot be read; the message names the file, the line and the problem."""


@dataclass(frozen=True, eq=False)
class Bvh:
    """A BVH skeleton and its motion, in the file's units and axes.

    Attributes
    ----------
    names : tuple of str
        The J joint names, parents before children (end sites are named ``<parent>_end``).
    parents : ndarray of shape (J,)
        Index of each joint's parent, -1 for a root.
    offsets : ndarray of shape (J, 3)
        Each joint's ``OFFSET`` in its parent's frame.
    channels : tuple of tuple of str
        The channel names of each joint, in the file's order (empty for end sites).
    motion : ndarray of shape (T, C)
        The motion block as in the file (positions in file units, rotations in degrees), C being the
        total channel count.
    frame_time : float
        Seconds per frame.
    path : Path or None
        The file it was read from.
    translation : {"add", "replace"}
        How position channels combine with the offset: added to it, or replacing it.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    motion: np.ndarray
    frame_time: float
    path: Path | None = None
    translation: str = "add"

    def __post_init__(self):
        if self.translation not in _TRANSLATIONS:
            raise ValueError(
                f"translation must be one of {_TRANSLATIONS}, not {self.translation!r}")

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return self.motion.shape[0]

    @property
    def fps(self) -> float:
        """Frame rate in frames per second."""
        return 1.0 / self.frame_time

    @property
    def channel_starts(self) -> np.ndarray:
        """Column of each joint's first channel in :attr:`motion`, shape (J,)."""
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        return np.concatenate([[0], np.cumsum(counts)[:-1]])

    def index(self, name: str) -> int:
        """Index of the joint called ``name``; a ``KeyError`` lists the names if there is none."""
        try:
            return self.names.index(name)
        except ValueError:
            message = f"no joint {name!r} in {self.path}; joints: {', '.join(self.names)}"
            raise KeyError(message) from None

    def world_positions(self, frames=None) -> np.ndarray:
        """Batched forward kinematics: every joint's world position in every frame.

        Parameters
        ----------
        frames : int, slice or array_like of int, optional
            The frames (rows of :attr:`motion`) to compute; all frames by default.

        Returns
        -------
        positions : ndarray of shape (T, J, 3)
            World positions in the file's units and axes (T = the number of frames selected).
        """
        motion = np.atleast_2d(self.motion if frames is None else self.motion[frames])
        T = motion.shape[0]
        starts = self.channel_starts
        add = self.translation == "add"
        rotations = np.empty((len(self.names), T, 3, 3))
        positions = np.empty((T, len(self.names), 3))
        for j, (parent, names) in enumerate(zip(self.parents, self.channels, strict=True)):
            local_t = np.broadcast_to(self.offsets[j], (T, 3)).copy()
            local_r = np.broadcast_to(np.eye(3), (T, 3, 3))
            for k, channel in enumerate(names):
                values = motion[:, starts[j] + k]
                if channel in _ROTATIONS:
                    local_r = local_r @ _ROTATIONS[channel](np.deg2rad(values))
                elif add:
                    local_t[:, _AXIS[channel[0]]] += values
                else:
                    local_t[:, _AXIS[channel[0]]] = values
            if parent < 0:
                rotations[j], positions[:, j] = local_r, local_t
            else:
                parent_r = rotations[parent]
                rotations[j] = parent_r @ local_r
                positions[:, j] = positions[:, parent] + np.einsum("tab,tb->ta", parent_r, local_t)
        return positions


# ---------------------------------------------------------------------------- parsing
class _Tokens:
    """The hierarchy's whitespace-separated words with their line numbers, read one at a time."""

    def __init__(self, lines: list[str], path: Path):
        self.words = [(w, n) for n, line in enumerate(lines, 1) for w in line.split()]
        self.lines = lines
        self.path = path
        self.i = 0

    def error(self, message: str, line: int | None = None) -> BvhError:
        if line is None:
            line = self.words[min(self.i, len(self.words) - 1)][1] if self.words else 1
        return BvhError(f"{self.path}, line {line}: {message}")

    def peek(self) -> str | None:
        return self.words[self.i][0] if self.i < len(self.words) else None

    def next(self, what: str) -> tuple[str, int]:
        if self.i >= len(self.words):
            raise self.error(f"unexpected end of file, expected {what}", len(self.lines))
        word = self.words[self.i]
        self.i += 1
        return word

    def expect(self, text: str) -> int:
        word, line = self.next(repr(text))
        if word != text:
            raise self.error(f"expected {text!r}, found {word!r}", line)
        return line

    def number(self, what: str) -> float:
        word, line = self.next(what)
        try:
            value = float(word)
        except ValueError:
            raise self.error(f"{what}: {word!r} is not a number", line) from None
        if not np.isfinite(value):
            raise self.error(f"{what}: {word!r} is not a finite number", line)
        return value

    def rest_of_line(self, line: int) -> str:
        """The words left on ``line`` (a joint name may contain spaces), without a trailing '{'."""
        words = []
        while self.i < len(self.words) and self.words[self.i][1] == line:
            words.append(self.words[self.i][0])
            self.i += 1
        if words and words[-1] == "{":
            self.i -= 1
            words.pop()
        return " ".join(words)


class _Skeleton:
    """The hierarchy as it is read: parallel lists, one entry per joint."""

    def __init__(self):
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[tuple[float, float, float]] = []
        self.channels: list[tuple[str, ...]] = []

    def add(self, tokens: _Tokens, name: str, parent: int, line: int) -> int:
        if name in self.names:
            raise tokens.error(f"duplicate joint name {name!r}", line)
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append((0.0, 0.0, 0.0))
        self.channels.append(())
        return len(self.names) - 1


def _offset(tokens: _Tokens) -> tuple[float, float, float]:
    return tuple(tokens.number(f"OFFSET {axis}") for axis in "xyz")


def _channels(tokens: _Tokens) -> tuple[str, ...]:
    word, line = tokens.next("the channel count")
    if not word.isdigit() or int(word) > len(CHANNEL_NAMES):
        raise tokens.error(f"CHANNELS count {word!r} is not an integer from 0 to 6", line)
    names = []
    for _ in range(int(word)):
        name, line = tokens.next("a channel name")
        if name not in CHANNEL_NAMES:
            raise tokens.error(
                f"unknown channel name {name!r} (expected {', '.join(CHANNEL_NAMES)})", line)
        if name in names:
            raise tokens.error(f"channel {name!r} listed twice", line)
        names.append(name)
    return tuple(names)


def _joint(tokens: _Tokens, skeleton: _Skeleton, name: str, parent: int, line: int) -> None:
    """Read one ``ROOT``/``JOINT`` block (after its name) and its children, recursively."""
    j = skeleton.add(tokens, name, parent, line)
    tokens.expect("{")
    has_offset = False
    while True:
        word, line = tokens.next("'}' closing joint " + repr(name))
        if word == "OFFSET":
            skeleton.offsets[j], has_offset = _offset(tokens), True
        elif word == "CHANNELS":
            skeleton.channels[j] = _channels(tokens)
        elif word == "JOINT":
            _joint(tokens, skeleton, tokens.rest_of_line(line), j, line)
        elif word == "End":
            tokens.expect("Site")
            end = skeleton.add(tokens, f"{name}_end", j, line)
            tokens.expect("{")
            tokens.expect("OFFSET")
            skeleton.offsets[end] = _offset(tokens)
            tokens.expect("}")
        elif word == "}":
            break
        else:
            raise tokens.error(f"unexpected {word!r} in joint {name!r}", line)
    if not has_offset:
        raise tokens.error(f"joint {name!r} has no OFFSET", line)


def _hierarchy(lines: list[str], path: Path) -> _Skeleton:
    tokens = _Tokens(lines, path)
    tokens.expect("HIERARCHY")
    skeleton = _Skeleton()
    while tokens.peek() == "ROOT":
        _, line = tokens.next("ROOT")
        _joint(tokens, skeleton, tokens.rest_of_line(line), -1, line)
    if not skeleton.names:
        raise tokens.error("no ROOT joint in the HIERARCHY")
    if tokens.peek() is not None:
        raise tokens.error(f"unexpected {tokens.peek()!r} after the HIERARCHY")
    return skeleton


def _header_value(lines: list[str], n: int, key: str, path: Path) -> str:
    """The text after ``key`` on line ``n`` (0-based), e.g. ``Frames: 120`` -> ``'120'``."""
    if n >= len(lines) or not lines[n].strip().startswith(key):
        raise BvhError(f"{path}, line {n + 1}: expected {key!r} after MOTION")
    return lines[n].strip()[len(key):].strip()


def _motion(lines: list[str], start: int, n_channels: int, path: Path) -> tuple[np.ndarray, float]:
    """Read the motion block whose ``MOTION`` keyword is on line ``start`` (0-based)."""
    frames_text = _header_value(lines, start + 1, "Frames:", path)
    if not frames_text.isdigit():
        raise BvhError(f"{path}, line {start + 2}: Frames: {frames_text!r} is not a frame count")
    frame_time_text = _header_value(lines, start + 2, "Frame Time:", path)
    try:
        frame_time = float(frame_time_text)
    except ValueError:
        frame_time = np.nan
    if not frame_time > 0 or not np.isfinite(frame_time):
        raise BvhError(f"{path}, line {start + 3}: Frame Time: {frame_time_text!r} is not a "
                       "positive number of seconds")
    T = int(frames_text)
    rows = [(n, line.split())
            for n, line in enumerate(lines[start + 3:], start + 4) if line.strip()]
    if len(rows) < T:
        raise BvhError(f"{path}, line {len(lines)}: truncated motion block: Frames: declares {T} "
                       f"frames but the file has {len(rows)} frame lines")
    if len(rows) > T:
        raise BvhError(f"{path}, line {rows[T][0]}: {len(rows) - T} more frame lines than the "
                       f"{T} that Frames: declares")
    for n, words in rows:
        if len(words) != n_channels:
            raise BvhError(f"{path}, line {n}: {len(words)} values, but the HIERARCHY has "
                           f"{n_channels} channels" + (" (short line)" if len(words) < n_channels
                                                       else ""))
    try:
        motion = np.array([words for _, words in rows], dtype=float).reshape(T, n_channels)
    except ValueError:
        raise _bad_number(rows, path) from None
    if not np.all(np.isfinite(motion)):
        raise _bad_number(rows, path)
    return motion, frame_time


def _is_finite_number(word: str) -> bool:
    try:
        return bool(np.isfinite(float(word)))
    except ValueError:
        return False


def _bad_number(rows: list[tuple[int, list[str]]], path: Path) -> BvhError:
    """The error for the first value of the motion block that is not a finite number."""
    n, k, word = next((n, k, word) for n, words in rows for k, word in enumerate(words)
                      if not _is_finite_number(word))
    return BvhError(f"{path}, line {n}: value {k + 1}, {word!r}, is not a finite number")


def read_bvh(path, translation: str = "add") -> Bvh:
    """Read a BVH file.

    Parameters
    ----------
    path : str or Path
    translation : {"add", "replace"}
        Whether a joint's position channels are added to its ``OFFSET`` (the Biovision definition)
        or replace it (as Blender writes them).

    Returns
    -------
    Bvh
        The skeleton (end sites included as ``<parent>_end`` joints) and its motion.

    Raises
    ------
    BvhError
        If the file is not valid BVH: a missing ``HIERARCHY`` or ``MOTION``, an unknown channel
        name, a truncated motion block, a frame line with the wrong number of values, a bad number.
        The message names the file and the line.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="strict").splitlines()
    except UnicodeDecodeError as err:
        raise BvhError(f"{path}: not a text file ({err})") from None
    motion_line = next((n for n, line in enumerate(lines) if line.strip() == "MOTION"), None)
    if motion_line is None:
        raise BvhError(f"{path}, line {len(lines)}: no MOTION section")
    skeleton = _hierarchy(lines[:motion_line], path)
    channels = tuple(skeleton.channels)
    motion, frame_time = _motion(lines, motion_line, sum(len(c) for c in channels), path)
    parents = np.array(skeleton.parents, dtype=np.int64)
    offsets = np.array(skeleton.offsets, dtype=float).reshape(-1, 3)
    for array in (parents, offsets, motion):
        array.setflags(write=False)
    return Bvh(tuple(skeleton.names), parents, offsets, channels, motion, frame_time, path,
               translation)
