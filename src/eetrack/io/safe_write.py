"""Writing a file so that nothing of the user's is lost or written through a planted link.

Every file eetrack writes (exports, priors, keypoints, checkpoints, summaries, videos) goes
through :func:`atomic_path`: the content is written to a temporary file created exclusively
(:func:`tempfile.mkstemp`, ``O_EXCL``, so no planted file or link of a predictable name is
opened) beside the target, and moved onto the target with :func:`os.replace` only when it is
complete. A reader never sees half a file, a failed or interrupted write leaves the old file as it
was (and no temporary one), and a write error (``[Errno 27] File too large``, a full disk) is one
line naming the target file.

A target that is a symbolic link is refused (:func:`check_target`): eetrack never writes into a
link's target. Names are checked before any work: the temporary name is the target's name plus
at most :data:`TEMP_EXTRA` characters, which must fit the file system's ``NAME_MAX`` and
``PATH_MAX``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["FILE_EXTRA", "TEMP_EXTRA", "WriteError", "atomic_path", "check_name",
           "check_not_input", "check_target",
           "copy_file", "public_mode", "read_json", "write_bytes", "write_text"]

#: characters eetrack adds to an output's name for the names it derives, at most (the longest is
#: the checkpoint's temporary file ``..<name>.checkpoint.<8 random>.tmp``, 28)
TEMP_EXTRA = 32
#: characters :func:`atomic_path` adds to a file's name (``.<name>.<8 random><suffix>``)
FILE_EXTRA = 16


class WriteError(ValueError):
    """A file or folder that cannot be written as asked; the message names it and why."""


def check_name(path: Path, extra: int = TEMP_EXTRA) -> None:
    """Check that ``path`` and its temporary names (``extra`` more characters) fit.

    Raises
    ------
    WriteError
        If the name plus ``extra`` exceeds the file system's ``NAME_MAX`` or the absolute path
        plus ``extra`` its ``PATH_MAX``.
    """
    path = Path(os.path.abspath(path))
    existing = next((p for p in [path.parent, *path.parent.parents] if p.is_dir()), Path("/"))
    try:
        name_max = os.pathconf(existing, "PC_NAME_MAX")
        path_max = os.pathconf(existing, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    for part in path.parts[1:]:
        if len(os.fsencode(part)) > name_max:
            raise WriteError(f"{path}: the name {part[:40]}... is longer than the "
                             f"{name_max} characters the file system allows")
    if len(os.fsencode(path.name)) + extra > name_max:
        raise WriteError(f"{path}: the name is too long: {len(os.fsencode(path.name))} "
                         f"characters, at most {name_max - extra} leave room for eetrack's "
                         "temporary names")
    if len(os.fsencode(str(path))) + extra >= path_max:
        raise WriteError(f"{path}: the path is too long for the file system ({path_max} bytes "
                         "with eetrack's temporary names)")


def check_target(path) -> Path:
    """Check, before any work, that ``path`` can be written as a file; return it.

    Raises
    ------
    WriteError
        If ``path`` is a symbolic link (its target is never written), a folder, lies in a
        folder that does not exist or cannot be written, or its name is too long.
    """
    path = Path(path)
    if path.is_symlink():
        raise WriteError(f"{path}: is a symbolic link; eetrack does not write through links "
                         "(remove it or choose another name)")
    if path.is_dir():
        raise WriteError(f"{path}: is a folder, not a file")
    parent = path.parent
    if not parent.is_dir():
        raise WriteError(f"{path}: no such folder {parent}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise WriteError(f"{path}: the folder {parent} is not writable")
    check_name(path, FILE_EXTRA)
    return path


def check_not_input(path, inputs) -> None:
    """Refuse to write ``path`` where it is one of the ``inputs`` or inside an input folder.

    Raises
    ------
    WriteError
        If ``path`` resolves to an existing input, or lies in an input folder (a sequence).
    """
    target = Path(os.path.realpath(path))
    for given in inputs:
        if given is None or not os.path.lexists(given):
            continue
        source = Path(os.path.realpath(given))
        if target == source or target.is_relative_to(source):
            where = "is" if target == source else "lies in"
            raise WriteError(f"{path}: {where} the input {given}; eetrack does not write over "
                             "what it reads: choose another --out")


def public_mode(folder: bool = False) -> int:
    """The mode of a new file (or folder) under the current umask (mkstemp's are private)."""
    umask = os.umask(0)
    os.umask(umask)
    return (0o777 if folder else 0o666) & ~umask


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """A temporary file beside ``path`` to write into; it replaces ``path`` when the block ends.

    The temporary file is created exclusively, empty, with ``path``'s suffix (for writers that
    choose the format by it; ``.tmp`` for a suffix of more than 5 characters). When the block
    raises, it is removed and ``path`` is unchanged; an :class:`OSError` without a file name (a
    full disk, a file too large) becomes a :class:`WriteError` naming ``path``.

    Yields
    ------
    Path
        The temporary file.
    """
    path = check_target(path)
    suffix = path.suffix if 0 < len(path.suffix) <= 5 else ".tmp"  # within FILE_EXTRA
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if path.is_symlink():  # planted while writing: replace the link itself, not its target
            path.unlink()
        os.chmod(tmp, public_mode())
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        if err.filename is not None and Path(err.filename) != tmp:
            raise
        raise WriteError(f"{path}: cannot be written: {err.strerror or err}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`); return ``path``."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding=encoding, newline="") as f:
        f.write(text)
    return Path(path)


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_path`); return ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def copy_file(source, path) -> Path:
    """Copy the content of the regular file ``source`` to the new file ``path`` atomically.

    ``source`` may be a link to a regular file (its content is copied; ``path`` is a regular
    file, never a link); a link to anything else (a device, a pipe, a folder, nothing) is
    refused, checked on the opened file, so that a planted link cannot make eetrack read an
    endless device or hang on a pipe. The times are kept.

    Raises
    ------
    WriteError
        If ``source`` is not (a link to) a regular file.
    """
    source = Path(source)
    try:
        fd = os.open(source, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as err:
        raise WriteError(f"{source}: cannot be read: {err.strerror}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        what = ("a link to something that is not a regular file" if source.is_symlink()
                else "not a regular file")
        raise WriteError(f"{source}: {what}; eetrack copies only regular files")
    with os.fdopen(fd, "rb") as f:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as out:
                shutil.copyfileobj(f, out, 1 << 20)
            os.utime(tmp, ns=(st.st_atime_ns, st.st_mtime_ns))
    return Path(path)


def read_json(path, error: type[Exception], text: str | None = None,
              problem: str = "not a readable JSON file"):
    """``path``'s JSON (or ``text``, read from it), any error one line naming the file.

    ``problem`` starts the message of a text that is not JSON.

    Raises
    ------
    error
        If the file cannot be read, is not JSON or is nested too deeply for Python's parser.
    """
    try:
        if text is None:
            text = Path(path).read_text(encoding="utf-8")
        return json.loads(text)
    except OSError as err:
        raise error(f"{path}: cannot be read: {err.strerror or err}") from None
    except RecursionError:
        raise error(f"{path}: {problem}: nested too deeply") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise error(f"{path}: {problem}: {err}") from None
