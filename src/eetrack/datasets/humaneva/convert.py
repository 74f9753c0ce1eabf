"""Convert a HumanEva-I trial into an eetrack sequence folder (see :func:`convert`)."""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from eetrack.datasets.humaneva.joints import ENDPOINT_NAMES
from eetrack.datasets.humaneva.layout import VIDEO_FPS, HumanEvaError, first_frame, partition_frames
from eetrack.datasets.humaneva.trial import HumanEvaTrial
from eetrack.geometry.body import BodyShape
from eetrack.io.safe_write import atomic_path
from eetrack.io.sequence import GroundTruth, write_sequence

__all__ = ["convert", "parse_frames"]

PARTITIONS = ("validate", "train", "test")


def parse_frames(frames: str | None, subject: str, action: str, trial: int, last: int
                 ) -> tuple[int, int]:
    """The synced frames a ``frames`` option selects.

    Parameters
    ----------
    frames : str or None
        ``"validate"``, ``"train"`` or ``"test"`` (the dataset's partition, cut at ``last`` with a
        warning when the files are shorter), ``"A:B"`` (synced frames A to B inclusive, as in the
        dataset's tables) or None (every usable synced frame).
    subject, action : str
    trial : int
    last : int
        The last synced frame the files cover.

    Returns
    -------
    first, last : int
        Synced frame numbers, inclusive.
    """
    lowest = first_frame(trial)
    if frames is None:
        a, b = lowest, last
    elif frames in PARTITIONS:
        a, b = partition_frames(subject, action, trial, frames)
        if b > last:
            warnings.warn(f"{subject} {action} {trial}: the {frames} partition ends at synced "
                          f"frame {b} but the files end at {last}; converting {a}-{last}",
                          stacklevel=3)
            b = last
    else:
        match = re.fullmatch(r"\s*(\d+)\s*:\s*(\d+)\s*", str(frames))
        if match is None:
            raise HumanEvaError(f"frames must be one of {PARTITIONS}, 'A:B' or None, "
                                f"got {frames!r}")
        a, b = int(match[1]), int(match[2])
        if a < lowest:
            raise HumanEvaError(f"frames {frames}: synced frames before {lowest} of trial {trial} "
                                "are not used (the XVID decoder repeats the first frames)")
        if b > last:
            raise HumanEvaError(f"frames {frames}: the files end at synced frame {last}")
    if not lowest <= a <= b:
        raise HumanEvaError(f"{subject} {action} {trial}: no synced frames in {a}-{b} "
                            f"(usable: {lowest}-{last})")
    return a, b


def convert(root, subject: str = "S1", action: str = "Walking", trial: int = 1,
            cameras: Sequence[str] = ("C1", "C2", "C3"), frames: str | None = None,
            out=None, image_format: str = "png") -> Path:
    """Convert a HumanEva-I trial into a sequence folder with ground truth.

    Reads ROOT/<subject>/{Calibration_Data, Image_Data, Sync_Data, Mocap_Data} as distributed
    (docs/humaneva-format.md) and writes calibration.toml (metres), images/<camera>/ (the synced
    frames), sequence.toml (fps 60, Z up, metres, [body] with the actor's .mp measurements,
    cone radii and segment lengths from the mocap), groundtruth.npz (the official 15 joints in
    eetrack's joint order, metres; frames with missing markers are invalid) and humaneva.npz
    (synced frame numbers, mocap rows, video frame indices and the 20 official end points, for
    the official error).

    Parameters
    ----------
    root : str or Path
        The HumanEva folder holding S1, S2, ...
    subject, action : str
        E.g. S1, Walking (actions: Walking Jog ThrowCatch Gestures Box Combo).
    trial : int
        1, 2 or 3.
    cameras : sequence of str
        E.g. C1, C2, C3 (also BW1..BW4).
    frames : str or None
        validate, train or test (the dataset's partition), A:B (synced frames A to B inclusive,
        numbered as in the dataset's tables) or None for every usable synced frame. Synced frames
        1-5 of trials 1 and 2 are never used (XVID start bug).
    out : str or Path, optional
        The sequence folder to create (absent or empty); default ``<subject>_<action>_<trial>``.
    image_format : str
        png (lossless, about 0.5 MB a frame) or jpg.

    Returns
    -------
    Path
        The sequence folder.

    Raises
    ------
    HumanEvaError
        Unknown names, missing or corrupt files, or frames outside the files.
    """
    cameras = tuple(cameras)
    if not cameras:
        raise HumanEvaError("convert: give at least one camera")
    trial_data = HumanEvaTrial.open(root, subject, action, trial, cameras)
    trial = trial_data.files.trial
    first, last = parse_frames(frames, subject, action, trial, trial_data.last_frame())
    ks = np.arange(first, last + 1)
    endpoints, joints, valid = trial_data.groundtruth(ks)
    body = {
        "measurements_mm": dict(trial_data.measurements),
        "radii": {k: list(v) for k, v in trial_data.body_radii().items()},
    }
    if "Height" in trial_data.measurements:
        body["stature_m"] = trial_data.measurements["Height"] / 1000.0
    if valid.any():
        body["lengths"] = BodyShape.from_joints(joints[valid]).lengths
    out = Path(out if out is not None else f"{subject}_{action}_{trial}")
    write_sequence(out, trial_data.cameras, trial_data.images(ks),
                   groundtruth=GroundTruth(joints, valid), fps=VIDEO_FPS, body=body,
                   image_format=image_format)
    sync = trial_data.sync
    with atomic_path(out / "humaneva.npz") as tmp, open(tmp, "wb") as f:
        np.savez(f, subject=subject, action=action, trial=trial,
                 cameras=np.array(cameras), frames=ks, mocap_time=sync.mocap_time(ks),
                 video_frames=np.stack([sync.video_index(c, ks) for c in cameras]),
                 endpoints=endpoints, endpoint_names=np.array(ENDPOINT_NAMES))
    return out
