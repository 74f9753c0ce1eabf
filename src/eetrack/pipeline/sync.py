"""Synchronising a sequence's cameras: what ``eetrack sync`` does.

:func:`sync_sequence` takes the keypoints as ``eetrack track`` does
(:func:`eetrack.pipeline.run.sequence_keypoints`: given, the sequence's own or detected), estimates
the offsets (:func:`eetrack.calibration.sync.estimate_offsets`) and writes the offsets file
(:func:`eetrack.calibration.offsets.write_offsets`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eetrack.calibration.offsets import write_offsets
from eetrack.calibration.sync import SyncResult, estimate_offsets, warn_if_short
from eetrack.io.keypoints import KEYPOINTS_FILE
from eetrack.io.person_masks import MASKS_FILE
from eetrack.io.safe_write import check_not_input, check_target
from eetrack.io.sequence import SequenceFolder
from eetrack.pipeline.run import check_not_in_frames, sequence_keypoints

__all__ = ["DEFAULT_MAX_OFFSET_S", "MIN_SHARED_S", "sync_sequence"]

#: the largest offset searched by default, seconds (at most a third of the sequence)
DEFAULT_MAX_OFFSET_S = 2.0
#: below this much time of the person seen by two cameras or more, seconds, a warning: on the
#: BlazePose renders of docs/sync.md, 1.3 s walks were off by up to 0.91 frame, 4 s walks by at
#: most 0.36
MIN_SHARED_S = 4.0
#: a sequence folder's own files, never replaced by an offsets file
SEQUENCE_FILES = ("calibration.toml", "sequence.toml", "groundtruth.npz", KEYPOINTS_FILE,
                  MASKS_FILE)


def sync_sequence(sequence: str | Path, out: str | Path, keypoints: str | Path | None = None,
                  max_offset: int | None = None, overwrite: bool = False,
                  progress: bool = True, seed: int = 0) -> SyncResult:
    """Estimate the time offsets of a sequence's cameras and write them to ``out``.

    Parameters
    ----------
    sequence : str or Path
        The sequence folder (with its calibration).
    out : str or Path
        The offsets file to write (``offsets.toml``, in the sequence folder if you like); not
        one of the sequence's own files, not inside its frames.
    keypoints : str or Path, optional
        A ``keypoints2d.npz`` or an OpenPose/Pose2Sim JSON folder (default: the sequence's own,
        else detected and saved into it).
    max_offset : int, optional
        The largest offset searched between two cameras, frames (default
        :data:`DEFAULT_MAX_OFFSET_S` seconds, at most a third of the frames).
    overwrite : bool
        Replace an existing ``out``.
    progress : bool
        Show the detector's progress bar.
    seed : int
        Of the bootstrap of the uncertainties.

    Returns
    -------
    SyncResult

    Raises
    ------
    ValueError
        In one line: the sequence, the keypoints, ``out``, or too little to synchronise on
        (:class:`eetrack.calibration.sync.SyncError`).
    """
    out, sequence = Path(out), Path(sequence)
    check_target(out)
    own = [sequence / name for name in SEQUENCE_FILES]
    check_not_input(out, [Path(p) for p in (keypoints, *own) if p])
    check_not_in_frames(out, sequence)
    if out.exists() and not overwrite:
        raise ValueError(f"{out}: exists; pass --overwrite to replace it")
    with SequenceFolder.open(sequence) as seq:
        if max_offset is None:
            max_offset = min(round(DEFAULT_MAX_OFFSET_S * seq.fps), seq.n_frames // 3)
        found = sequence_keypoints(seq, keypoints, progress=progress)
        result = estimate_offsets(found, seq.cameras, max_offset, np.random.default_rng(seed))
        warn_if_short(found, seq.fps, MIN_SHARED_S, f"offsets from walks under "
                      f"{MIN_SHARED_S:g} s were off by up to 0.9 frame (docs/sync.md)",
                      f"record at least {MIN_SHARED_S:g} s of motion")
    write_offsets(out, result)
    return result
