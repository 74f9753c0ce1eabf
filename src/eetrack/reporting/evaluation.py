"""HumanEva-style 3D pose error: per-joint distances, summaries and left/right leg swaps.

The error of a frame is the mean over the 15 joints (:data:`eetrack.geometry.body.JOINT_NAMES`) of
the Euclidean distance between estimated and true joint positions, in millimetres (MPJPE on the
15-joint HumanEva skeleton). The sequence error is its mean over the valid frames. The
pelvis-relative error first subtracts each pose's own pelvis from all its joints, removing the
global position; as in HumanEva's ``error_rel`` its frame mean is over the 14 joints other than
the pelvis (whose relative error is 0 by construction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eetrack.geometry.body import JOINT_NAMES

__all__ = ["ErrorSummary", "joint_errors_mm", "left_right_swaps", "summarise"]

_PELVIS = JOINT_NAMES.index("pelvis")
_LEFT_LEG = [JOINT_NAMES.index(n) for n in ("l_knee", "l_ankle")]
_RIGHT_LEG = [JOINT_NAMES.index(n) for n in ("r_knee", "r_ankle")]


def _check(estimate, truth, valid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arrays of shape (T, 15, 3), (T, 15, 3), (T,); ``valid`` also excludes non-finite truth."""
    estimate = np.asarray(estimate, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    shape = (len(JOINT_NAMES), 3)
    if truth.ndim != 3 or truth.shape[1:] != shape:
        raise ValueError(f"truth must have shape (T, 15, 3), got {truth.shape}")
    if estimate.shape != truth.shape:
        raise ValueError(f"estimate must have the shape of truth {truth.shape}, "
                         f"got {estimate.shape}")
    T = truth.shape[0]
    valid = np.ones(T, bool) if valid is None else np.asarray(valid)
    if valid.shape != (T,) or valid.dtype != bool:
        raise ValueError(f"valid must be a bool array of shape ({T},), got {valid.dtype} "
                         f"{valid.shape}")
    return estimate, truth, valid & np.isfinite(truth).all(axis=(1, 2))


def joint_errors_mm(estimate, truth, valid=None, relative_to_pelvis: bool = False) -> np.ndarray:
    """Euclidean error of every joint in every frame.

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, 15, 3)
        Joint positions, metres, in :data:`~eetrack.geometry.body.JOINT_NAMES` order.
    valid : ndarray of shape (T,) of bool, optional
        Frames to evaluate (default: all); frames whose truth is not finite are never valid.
    relative_to_pelvis : bool
        Subtract each pose's pelvis from its joints before comparing.

    Returns
    -------
    ndarray of shape (T, 15)
        Millimetres; NaN in invalid frames.
    """
    estimate, truth, valid = _check(estimate, truth, valid)
    if relative_to_pelvis:
        estimate = estimate - estimate[:, _PELVIS:_PELVIS + 1]
        truth = truth - truth[:, _PELVIS:_PELVIS + 1]
    errors = 1000.0 * np.linalg.norm(estimate - truth, axis=-1)
    errors[~valid] = np.nan
    return errors


def _none_if_nan(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


@dataclass(frozen=True)
class ErrorSummary:
    """Errors of an estimated sequence against ground truth, millimetres.

    Attributes
    ----------
    mean_error_mm : float
        Mean over valid frames of the mean joint error (NaN when no frame is valid).
    per_joint_error_mm : dict of str to float
        Mean over valid frames, per joint, in JOINT_NAMES order.
    per_frame_error_mm : ndarray of shape (T,)
        Mean joint error per frame; NaN for invalid frames.
    max_frame_error_mm : float
    n_valid : int
    relative_mean_error_mm, relative_per_joint_error_mm, relative_per_frame_error_mm,
    relative_max_frame_error_mm :
        The same, pelvis-relative (frame means over the 14 joints other than the pelvis).
    """

    mean_error_mm: float
    per_joint_error_mm: dict[str, float]
    per_frame_error_mm: np.ndarray
    max_frame_error_mm: float
    n_valid: int
    relative_mean_error_mm: float
    relative_per_joint_error_mm: dict[str, float]
    relative_per_frame_error_mm: np.ndarray
    relative_max_frame_error_mm: float

    def to_dict(self) -> dict:
        """JSON-friendly dict: floats and lists, None in place of NaN."""
        out = {}
        for key, value in self.__dict__.items():
            if isinstance(value, dict):
                out[key] = {k: _none_if_nan(v) for k, v in value.items()}
            elif isinstance(value, np.ndarray):
                out[key] = [_none_if_nan(v) for v in value.tolist()]
            elif isinstance(value, float):
                out[key] = _none_if_nan(value)
            else:
                out[key] = value
        return out


def _frame_stats(errors: np.ndarray, valid: np.ndarray, joints: list[int]):
    """Per-frame means over ``joints``, overall mean, max and per-joint means."""
    per_frame = np.full(errors.shape[0], np.nan)
    per_frame[valid] = errors[valid][:, joints].mean(axis=1)
    if not valid.any():
        return per_frame, math.nan, math.nan, dict.fromkeys(JOINT_NAMES, math.nan)
    per_joint = errors[valid].mean(axis=0)
    return (per_frame, float(per_frame[valid].mean()), float(per_frame[valid].max()),
            {name: float(e) for name, e in zip(JOINT_NAMES, per_joint, strict=True)})


def summarise(estimate, truth, valid=None) -> ErrorSummary:
    """Summarise the error of an estimated sequence.

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, 15, 3)
        Metres.
    valid : ndarray of shape (T,) of bool, optional
        Frames to evaluate (default: all frames with finite truth).

    Returns
    -------
    ErrorSummary

    Raises
    ------
    ValueError
        Wrong shapes, or a non-finite estimate in a valid frame (exclude it with ``valid``).
    """
    estimate, truth, valid = _check(estimate, truth, valid)
    bad = np.flatnonzero(valid & ~np.isfinite(estimate).all(axis=(1, 2)))
    if bad.size:
        raise ValueError(f"estimate is not finite in valid frames {bad[:10].tolist()}"
                         f"{' ...' if bad.size > 10 else ''}: exclude them with valid")
    absolute = _frame_stats(joint_errors_mm(estimate, truth, valid), valid,
                            list(range(len(JOINT_NAMES))))
    relative = _frame_stats(joint_errors_mm(estimate, truth, valid, relative_to_pelvis=True),
                            valid, [j for j in range(len(JOINT_NAMES)) if j != _PELVIS])
    return ErrorSummary(
        mean_error_mm=absolute[1], per_joint_error_mm=absolute[3],
        per_frame_error_mm=absolute[0], max_frame_error_mm=absolute[2],
        n_valid=int(valid.sum()),
        relative_mean_error_mm=relative[1], relative_per_joint_error_mm=relative[3],
        relative_per_frame_error_mm=relative[0], relative_max_frame_error_mm=relative[2],
    )


def left_right_swaps(estimate, truth, valid=None, margin_mm: float = 20.0) -> np.ndarray:
    """Frames where the estimate has the legs swapped left for right.

    A valid frame is swapped when exchanging the estimate's left and right knees and ankles
    lowers their mean error by more than ``margin_mm``.

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, 15, 3)
        Metres.
    valid : ndarray of shape (T,) of bool, optional
    margin_mm : float
        How much closer the exchanged legs must be, millimetres.

    Returns
    -------
    ndarray of shape (T,) of bool
        False for invalid frames.
    """
    estimate, truth, valid = _check(estimate, truth, valid)
    legs = _LEFT_LEG + _RIGHT_LEG
    exchanged = _RIGHT_LEG + _LEFT_LEG
    direct = np.linalg.norm(estimate[:, legs] - truth[:, legs], axis=-1).mean(axis=1)
    swapped = np.linalg.norm(estimate[:, exchanged] - truth[:, legs], axis=-1).mean(axis=1)
    with np.errstate(invalid="ignore"):
        return valid & (1000.0 * (direct - swapped) > margin_mm)
