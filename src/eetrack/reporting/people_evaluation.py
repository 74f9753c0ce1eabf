"""A run of several people's output folder: its joints, and its scores against the truth.

:func:`score_people` matches every tracked person to the truth person it is nearest to (the
assignment of least total mean joint error over the frames both hold, SciPy's
``linear_sum_assignment``), scores each pair as one person's run is scored
(:func:`eetrack.reporting.outputs.evaluate_result`: HumanEva errors, the initial frame left out)
and counts **identity switches**: the frames where the truth person nearest to the tracked one
(mean joint distance) is not the one it was matched to.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from eetrack.datasets.people_truth import PeopleTruth
from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.npzfile import read_arrays
from eetrack.reporting.outputs import OutputError, evaluate_result, read_report

__all__ = ["load_people", "people_run", "refuse_people", "score_people"]


def _nan_mean(values: np.ndarray) -> np.ndarray:
    """The mean over the last axis of the finite values (NaN where none is)."""
    finite = np.isfinite(values)
    count = finite.sum(axis=-1)
    total = np.where(finite, values, 0.0).sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def score_people(joints: np.ndarray, frames: np.ndarray, person_ids, truth: PeopleTruth
                 ) -> list[dict]:
    """Each tracked person's errors against the truth person it matches.

    Parameters
    ----------
    joints : ndarray of shape (P, T, 15, 3)
        NaN where a person is not tracked.
    frames : ndarray of shape (T,) int
        Sequence frame of every row.
    person_ids : sequence of int of length P
    truth : PeopleTruth

    Returns
    -------
    list of dict
        Per tracked person (in order): ``id``, ``truth_id`` (None when unmatched: more tracked
        people than true ones, or no common frame), and for a match ``mean_error_mm``,
        ``max_frame_error_mm``, ``median_frame_error_mm``, ``evaluated_frames`` (count) and
        ``identity_switch_frames`` (count).
    """
    frames = np.asarray(frames)
    scores = [{"id": int(i), "truth_id": None} for i in person_ids]
    if len(joints) == 0 or truth.n_people == 0:
        return scores
    # distance[p, q, t]: mean joint distance of tracked person p to true person q in frame t
    distance = _nan_mean(np.linalg.norm(joints[:, None] - truth.joints[None][:, :, frames],
                                        axis=-1))
    mean = _nan_mean(distance)
    rows, cols = linear_sum_assignment(np.where(np.isfinite(mean), mean, 1e9))
    for p, q in zip(rows, cols, strict=True):
        tracked = np.flatnonzero(np.isfinite(joints[p]).all(axis=(1, 2)))
        both = tracked[truth.valid[q, frames[tracked]]]
        if not np.isfinite(mean[p, q]) or len(both) < 2:
            continue
        summary = evaluate_result(joints[p, both], frames[both], truth.person(q))
        nearest = np.nanargmin(np.where(np.isfinite(distance[p][:, both[1:]]),
                                        distance[p][:, both[1:]], np.inf), axis=0)
        scores[p].update({
            "truth_id": int(truth.person_ids[q]),
            "mean_error_mm": summary["mean_error_mm"],
            "max_frame_error_mm": summary["max_frame_error_mm"],
            "median_frame_error_mm": float(np.median([e for e in summary["per_frame_error_mm"]
                                                      if e is not None])),
            "evaluated_frames": len(both) - 1,
            "identity_switch_frames": int((nearest != q).sum())})
    return scores


def people_run(out: Path) -> dict | None:
    """The ``report.json`` of ``out`` when it is a run of several people (else None)."""
    report = read_report(out)
    return report if report is not None and report.get("people_mode") == "all" else None


def load_people(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``joints`` (P, T, 15, 3), ``frames`` (T,) and ``person_ids`` (P,) of a run of people.

    Raises
    ------
    OutputError
        Naming ``joints.npz`` when it is missing, unreadable or of other shapes.
    """
    path = Path(out) / "joints.npz"
    if not path.is_file():
        raise OutputError(f"{path} does not exist: is {out} an eetrack output folder?")
    arrays = read_arrays(path, OutputError)
    joints, frames, ids = (arrays.get(k) for k in ("joints", "frames", "person_ids"))
    if joints is None or frames is None or ids is None or joints.ndim != 4 \
            or joints.shape[1:] != (len(frames), len(JOINT_NAMES), 3) \
            or ids.shape != (len(joints),):
        raise OutputError(f"{path}: not the joints.npz of `eetrack track --people all` "
                          "(joints (P, T, 15, 3), frames (T,), person_ids (P,))")
    return joints, frames, ids


def refuse_people(out: Path, command: str) -> None:
    """Raise for a run of several people given to a command that takes one person's run."""
    report = people_run(out)
    if report is not None:
        folders = [f"{out}/{p['folder']}" for p in report.get("people", []) if "folder" in p]
        raise OutputError(f"{out}: a run of several people; {command} takes one person's "
                          f"folder: {', '.join(folders) or '(none was tracked)'}")
