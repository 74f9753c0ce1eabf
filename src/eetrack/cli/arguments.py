"""The ``eetrack`` command's argument types and parsing helpers (:mod:`eetrack.cli`)."""

from __future__ import annotations

import argparse
import math

__all__ = ["Parser", "UsageError", "count", "fraction", "frame_range", "frame_slice", "names",
           "number", "positive", "seed", "threads"]


class UsageError(Exception):
    """A command line that the parser refused (reported by :func:`main`, exit status 2)."""

    def __init__(self, prog: str, message: str):
        super().__init__(message)
        self.prog = prog


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors reach :func:`main` instead of exiting with a usage text."""

    def error(self, message):
        """Raise the error for :func:`main` to report on one line."""
        raise UsageError(self.prog, message)


def number(text: str, kind, ok, wanted: str):
    """``kind(text)`` when it is finite and ``ok``; else an argparse error saying ``wanted``."""
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value) or not ok(value):
        raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}")
    return value


def count(text: str) -> int:
    """A whole number >= 1 (an argparse type)."""
    return number(text, int, lambda v: v >= 1, "a whole number >= 1")


def track_length(text: str) -> int:
    """A whole number of frames >= 2: the first initialises, the others are tracked."""
    return number(text, int, lambda v: v >= 2,
                  "a whole number >= 2 (the first frame initialises, the others are tracked)")


def seed(text: str) -> int:
    """A whole number >= 0 (an argparse type)."""
    return number(text, int, lambda v: v >= 0, "a whole number >= 0")


def threads(text: str) -> int:
    """A thread count from 1 to the cores numba may use (an argparse type)."""
    from numba import config
    return number(text, int, lambda v: 1 <= v <= config.NUMBA_NUM_THREADS,
                   f"a whole number from 1 to {config.NUMBA_NUM_THREADS} (the cores numba may "
                   "use here; NUMBA_NUM_THREADS sets that)")


def positive(text: str) -> float:
    """A finite number > 0 (an argparse type)."""
    return number(text, float, lambda v: v > 0, "a number > 0")


def fraction(text: str) -> float:
    """A number in (0, 1] (an argparse type)."""
    return number(text, float, lambda v: 0 < v <= 1, "a number in (0, 1]")


def frame_slice(text: str) -> slice:
    """Parse ``--frames A:B``: frames A to B, B excluded, either end optional, none negative.

    The one reading of a sequence's ``A:B`` (``track``, ``batch``, ``train-appearance``);
    HumanEva's ``A:B`` counts the dataset's synced frames, inclusive, as its tables do
    (:func:`eetrack.datasets.humaneva.convert.parse_frames`).
    """
    try:
        a, b = text.split(":")
        start, stop = int(a) if a else 0, int(b) if b else None
    except ValueError:
        raise ValueError(f"--frames must look like A:B (A: or :B also work), got {text!r}"
                         ) from None
    if start < 0 or (stop is not None and stop < 0):
        raise ValueError(f"--frames {text}: frames are counted from 0, none is negative")
    return slice(start, stop)


def frame_range(text: str | None, n_frames: int) -> range:
    """The frames of ``--frames A:B`` (:func:`frame_slice`) in a sequence of ``n_frames``.

    All of them without ``A:B``; at least two.
    """
    if text is None:
        return range(n_frames)
    chosen = frame_slice(text)
    if chosen.start >= n_frames or (chosen.stop is not None and chosen.stop > n_frames):
        hint = (f"{chosen.start}: takes every frame from {chosen.start}"
                if chosen.start < n_frames - 1 else f"the last frame is {n_frames - 1}")
        raise ValueError(f"--frames {text}: the sequence has {n_frames} frames (0 to "
                         f"{n_frames - 1}); {hint}")
    frames = range(n_frames)[chosen]
    if len(frames) < 2:
        raise ValueError(f"--frames {text} selects {len(frames)} frame(s) of {n_frames}; "
                         "tracking needs at least 2")
    return frames


def names(text: str) -> list[str]:
    """The non-empty names of a comma-separated list."""
    return [c.strip() for c in text.split(",") if c.strip()]
