"""Writing TOML: the standard library reads it (:mod:`tomllib`) but cannot write it.

Arrays are written inline, so a 3x3 matrix stays one readable line; floats use ``repr`` and read
back exactly.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["format_toml"]

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_value(value) -> str:
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        if not math.isfinite(value):
            raise ValueError(f"cannot write the non-finite number {value} to TOML")
        return repr(float(value))
    if isinstance(value, str):
        return json.dumps(value)  # JSON string escapes are valid TOML basic-string escapes
    if isinstance(value, Sequence | np.ndarray):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} to TOML")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key)


def format_toml(data: Mapping, _table: tuple[str, ...] = ()) -> str:
    """Format a mapping as TOML text, arrays inline (compact matrices).

    Parameters
    ----------
    data : Mapping
        Keys are strings; values are bools, ints, finite floats, strings, (nested) sequences or
        arrays of those, or mappings (written as tables, nested ones as ``[a.b]``).

    Returns
    -------
    str
        TOML text that :mod:`tomllib` reads back to equal values (floats exactly).
    """
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items()
             if not isinstance(v, Mapping)]
    blocks = ["\n".join(lines) + "\n"] if lines else []
    for key, value in data.items():
        if isinstance(value, Mapping):
            name = (*_table, key)
            header = "[" + ".".join(_toml_key(k) for k in name) + "]\n"
            blocks.append(header + format_toml(value, name))
    return "\n".join(blocks)
