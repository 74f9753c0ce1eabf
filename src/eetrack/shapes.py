"""Checking an array's shape in one line, with one message format for every layer.

:func:`check_shape` replaces the hand-written ``if x.shape != ...: raise ValueError(...)``: the
expected shape is written as in the docstrings, ``("T", 15, 3)``, where a letter stands for any
size and the same letter for the same size, and the message is the docstring's too:
``joints must have shape (T, 15, 3), got (4, 15)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["check_shape", "shape_text"]


def shape_text(shape: tuple) -> str:
    """``("T", 15, 3)`` as ``(T, 15, 3)`` and ``(4,)`` as ``(4,)``."""
    parts = [str(n) for n in shape]
    return f"({parts[0]},)" if len(parts) == 1 else f"({', '.join(parts)})"


def _matches(actual: tuple[int, ...], shape: tuple) -> bool:
    if len(actual) != len(shape):
        return False
    bound: dict[str, int] = {}
    for n, want in zip(actual, shape, strict=True):
        if isinstance(want, str):
            if bound.setdefault(want, n) != n:
                return False
        elif n != want:
            return False
    return True


def check_shape(array, shape: tuple, name: str, *, where: str = "", finite: bool = False,
                error: type[Exception] = ValueError) -> np.ndarray:
    """Raise one line unless ``array`` has ``shape`` (and, with ``finite``, only finite values).

    Parameters
    ----------
    array : ndarray
    shape : tuple of int or str
        The expected shape; a str stands for any size, the same str for the same size.
    name : str
        The array's name in the message.
    where : str
        Prefix of the message (a file, a function), followed by ``": "``.
    finite : bool
        Also require every value to be finite.
    error : type of Exception
        The error raised (a layer's user-facing error type).

    Returns
    -------
    ndarray
        ``array``, unchanged.

    Raises
    ------
    error
        ``where: name must have shape (T, 15, 3), got (4, 15)`` (``must be finite with
        shape`` with ``finite``; no ``where: `` without ``where``).
    """
    ok = _matches(tuple(np.shape(array)), shape)
    if ok and finite:
        ok = bool(np.all(np.isfinite(array)))
    if not ok:
        prefix = f"{where}: " if where else ""
        need = f"be finite with shape {shape_text(shape)}" if finite else (
            f"have shape {shape_text(shape)}")
        raise error(f"{prefix}{name} must {need}, got {np.shape(array)}")
    return array
