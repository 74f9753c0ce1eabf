"""Model files: one ``.npz`` holding arrays and a JSON metadata string (priors, appearance)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["read_npz", "write_npz"]


def write_npz(path, metadata: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` and ``metadata`` (JSON, under the key ``metadata``) to ``path``."""
    path = Path(path)
    with open(path, "wb") as f:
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
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as err:
        raise error(f"{path}: not a readable .npz file: {err}") from None
    if "metadata" not in arrays:
        raise error(f"{path}: not a {what}: no metadata")
    try:
        metadata = json.loads(str(arrays.pop("metadata")))
    except json.JSONDecodeError as err:
        raise error(f"{path}: malformed {what}: the metadata is not JSON: {err}") from None
    if not isinstance(metadata, dict):
        raise error(f"{path}: malformed {what}: the metadata is not a JSON object")
    return metadata, arrays
