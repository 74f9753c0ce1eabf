"""Model files: one ``.npz`` holding arrays and a JSON metadata string (priors, appearance)."""

from __future__ import annotations

import json
import math
import zipfile
import zlib
from pathlib import Path

import numpy as np

from eetrack.io.safe_write import atomic_path, read_json

__all__ = ["read_arrays", "read_npz", "write_npz"]


def write_npz(path, metadata: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` and ``metadata`` (JSON, under the key ``metadata``) to ``path``."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, metadata=np.array(json.dumps(metadata)), **arrays)
    return path


def read_npz(path, error: type[Exception], what: str) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a file of :func:`write_npz`.

    Parameters
    ----------
    path : str or Path
    error : type of Exception
        Raised, naming the file, when it is missing, unreadable or has no valid metadata.
    what : str
        What the file should be, for the messages ("motion prior").

    Returns
    -------
    metadata : dict
    arrays : dict of str to ndarray
        Every array but the metadata.
    """
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: no such {what} file")
    arrays = read_arrays(path, error)
    if "metadata" not in arrays:
        raise error(f"{path}: not a {what}: no metadata")
    metadata = read_json(path, error, str(arrays.pop("metadata")),
                         f"malformed {what}: the metadata is not JSON")
    if not isinstance(metadata, dict):
        raise error(f"{path}: malformed {what}: the metadata is not a JSON object")
    return metadata, arrays


def read_arrays(path, error: type[Exception]) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file, read without unpickling.

    Parameters
    ----------
    path : str or Path
    error : type of Exception
        Raised with one line naming the file when it cannot be read as an ``.npz`` archive of
        plain arrays (empty, truncated, another format, or holding pickled Python objects).

    Returns
    -------
    dict of str to ndarray
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:  # np.load(path) leaks the file of a truncated .npz
            if zipfile.is_zipfile(f):
                _check_sizes(f, path, error)
            elif f.seek(0) == 0 and f.read(6) == b"\x93NUMPY":
                raise error(f"{path}: not a readable .npz file (a single .npy array)")
            f.seek(0)
            data = np.load(f, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise error(f"{path}: not a readable .npz file (a single .npy array)")
            with data:
                return {k: data[k] for k in data.files}
    except OSError as err:
        raise error(f"{path}: cannot be read: {err.strerror or err}") from None
    except (ValueError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        if isinstance(err, error):
            raise
        pickled = "Object arrays cannot be loaded" in str(err)
        reason = ("the file is empty" if path.stat().st_size == 0 else
                  "it holds pickled Python objects, which eetrack does not load" if pickled else
                  "truncated, or not a NumPy .npz archive")
        raise error(f"{path}: not a readable .npz file ({reason})") from None


def _check_sizes(f, path: Path, error: type[Exception]) -> None:
    """Refuse an archive whose arrays declare more bytes than they hold, before allocating.

    Every member's ``.npy`` header (shape and dtype) is read on its own: a crafted header of
    terabytes in a small file is one line naming the file, not a ``MemoryError``.
    """
    with zipfile.ZipFile(f) as archive:
        for info in archive.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with archive.open(info) as member:
                try:
                    version = np.lib.format.read_magic(member)
                    header = (np.lib.format.read_array_header_1_0 if version == (1, 0) else
                              np.lib.format.read_array_header_2_0)
                    shape, _, dtype = header(member, max_header_size=1 << 16)
                except ValueError as err:
                    raise error(f"{path}: the array {info.filename[:-4]!r} has a malformed "
                                f"header: {err}") from None
                declared = math.prod(shape) * dtype.itemsize
                if declared > info.file_size:
                    raise error(f"{path}: the array {info.filename[:-4]!r} declares shape "
                                f"{shape} of {dtype} ({declared / 2**30:.3g} GiB) but the file "
                                f"holds {info.file_size} bytes of it: corrupt or crafted")
