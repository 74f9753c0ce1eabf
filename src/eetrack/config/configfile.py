"""Configuration: frozen dataclasses are the one source of defaults.

A TOML file and command-line overrides fill them (:func:`from_dict`, :func:`load_config`);
unknown keys are an error naming the key and the section; the resolved configuration is written
next to every output (:func:`to_dict`, :func:`save_config`). Numbers must be finite (TOML's
``nan`` and ``inf`` are refused naming the key); the dataclasses check their ranges with
:func:`check_fields`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import numbers
import tomllib
import types
import typing
from pathlib import Path

from eetrack.io.safe_write import write_text
from eetrack.io.tomlfile import format_toml

__all__ = ["ConfigError", "check_fields", "from_dict", "load_config", "save_config", "to_dict"]


class ConfigError(ValueError):
    """A configuration file or override is invalid."""


def to_dict(config) -> dict:
    """A nested plain dict of a (nested) configuration dataclass.

    The keys of a dataclass's ``FLAT_SECTIONS`` (sub-dataclasses) stand in its own table, as a
    configuration file holds them (:func:`from_dict` reads them back).
    """
    flat = getattr(config, "FLAT_SECTIONS", ())
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value) and f.name in flat:
            out.update(to_dict(value))
        elif dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        else:
            out[f.name] = copy.deepcopy(value)
    return out


def _sectioned(cls, values: dict, where: str) -> dict:
    """``values`` of a table with flat sections (``cls.FLAT_SECTIONS``) grouped by section."""
    hints = typing.get_type_hints(cls)
    owner = {f.name: name for name in cls.FLAT_SECTIONS
             for f in dataclasses.fields(hints[name])}
    unknown = sorted(set(values) - set(owner))
    if unknown:
        raise ConfigError(f"unknown configuration key(s) {unknown} in {where}; "
                          f"known: {sorted(owner)}")
    grouped: dict = {}
    for key, value in values.items():
        grouped.setdefault(owner[key], {})[key] = value
    return grouped


def from_dict(cls, values: dict, section: str = ""):
    """Build dataclass ``cls`` from a nested dict, keeping defaults for missing keys.

    Parameters
    ----------
    cls : type
        A dataclass; fields that are dataclasses are filled from sub-tables, those of its
        ``FLAT_SECTIONS`` from the keys of its own table.
    values : dict
    section : str
        Name of the table, for error messages.

    Raises
    ------
    ConfigError
        On unknown keys or values of the wrong type.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    where = f"[{section}]" if section else "the top level"
    flat = getattr(cls, "FLAT_SECTIONS", ())
    if flat:  # the sections' keys stand in this table; errors name it
        return cls(**{name: from_dict(hints[name], part, section)
                      for name, part in _sectioned(cls, values, where).items()})
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"unknown configuration key(s) {unknown} in {where}; "
                          f"known: {sorted(fields)}")
    kwargs = {}
    for name, value in values.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ConfigError(f"{name} in {where} must be a table")
            kwargs[name] = from_dict(hint, value, f"{section}.{name}" if section else name)
            continue
        kwargs[name] = _coerce(value, hint, name, where)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"invalid configuration in {where}: {err}") from err


def _coerce(value, hint, name, where):
    values = value if isinstance(value, list | tuple) else [value]
    if any(isinstance(v, float) and not math.isfinite(v) for v in values):
        raise ConfigError(f"{name} in {where} must be a finite number, got {value!r}")
    base = typing.get_origin(hint) or hint
    if base is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if base in (int, str, bool) and type(value) is base:
        return value
    if base is typing.Union or base is type(None) or base is types.UnionType:
        return value
    if base is tuple and isinstance(value, list | tuple):
        return tuple(value)
    if isinstance(value, base) and not isinstance(value, bool):  # True is an int, not a count
        return value
    raise ConfigError(f"{name} in {where} must be {getattr(base, '__name__', base)}, "
                      f"got {value!r}")


def check_fields(config, *, positive=(), nonnegative=(), counts=(), probabilities=()) -> None:
    """Check the ranges of a configuration dataclass's fields (call it in ``__post_init__``).

    Parameters
    ----------
    config : dataclass instance
    positive, nonnegative : iterable of str
        Fields that must be finite numbers > 0, respectively >= 0.
    counts : iterable of str
        Fields that must be whole numbers >= 1.
    probabilities : iterable of str
        Fields that must be numbers in [0, 1].

    Raises
    ------
    ValueError
        Naming the first field out of its range and its value (:func:`from_dict` adds the
        section).
    """
    rules = [(positive, lambda v: math.isfinite(v) and v > 0, "a finite number > 0"),
             (nonnegative, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0"),
             (counts, lambda v: isinstance(v, numbers.Integral) and v >= 1,
              "a whole number >= 1"),
             (probabilities, lambda v: 0 <= v <= 1, "a number in [0, 1]")]
    for names, ok, wanted in rules:
        for name in names:
            value = getattr(config, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not ok(value):
                raise ValueError(f"{name} must be {wanted}, got {value!r}")


def load_config(cls, path: str | Path | None = None, overrides: dict | None = None):
    """Defaults of ``cls``, updated by a TOML file, then by overrides (nested dicts)."""
    values: dict = {}
    if path is not None:
        path = Path(path)
        if path.is_dir():
            raise ConfigError(f"configuration file {path} is a folder, not a TOML file")
        try:
            values = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise ConfigError(f"configuration file {path} does not exist") from err
        except OSError as err:
            raise ConfigError(f"configuration file {path} cannot be read: {err.strerror}"
                              ) from err
        except UnicodeDecodeError as err:
            raise ConfigError(f"configuration file {path} is not a text (UTF-8) file") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"configuration file {path} is not valid TOML: {err}") from err
    for key, value in (overrides or {}).items():
        if isinstance(value, dict):
            values.setdefault(key, {}).update(value)
        else:
            values[key] = value
    try:
        return from_dict(cls, values)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}" if path else str(err)) from err


def save_config(config, path: str | Path) -> None:
    """Write the configuration as TOML; ``--config`` reads it back to the same run.

    A first comment line says that a count or density of 0 is the method's default
    (``report.json`` has the values used).
    """
    write_text(path, "# eetrack configuration; particles, layers or contour_density = 0 "
               "take the method's default\n# (report.json has the values used)\n"
               + format_toml(_toml_safe(to_dict(config))))


def _toml_safe(value):
    if isinstance(value, dict):
        return {k: _toml_safe(v) for k, v in value.items() if v is not None}
    if isinstance(value, tuple):
        return [_toml_safe(v) for v in value]
    return value
