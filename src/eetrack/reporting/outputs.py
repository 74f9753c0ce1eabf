"""The tracking output folder (docs/conventions.md): joints.npz, report.json, config.toml, plots.

A user's results are never half-written or mixed with an older run's, and nothing of the user's
is replaced: :func:`check_output_folder` refuses an unusable ``--out`` before any tracking (a
folder of the user's, the working or home folder, the sequence or a folder holding it; with
``--overwrite`` only an earlier eetrack output may be replaced) and locks it
(:mod:`eetrack.io.owned_folder`); :func:`write_outputs` writes everything into a hidden
temporary folder beside the target, marks ``report.json`` ``"status": "complete"`` as the last
step, and only then puts the folder in place, if ``--out`` is still as it was checked (else the
results stay in the temporary folder, which the error names). An interrupted run leaves no
folder that looks complete.
"""

from __future__ import annotations

import atexit
import json
import os
from pathlib import Path

import numpy as np

from eetrack.config.configfile import save_config, to_dict
from eetrack.geometry.body import JOINT_NAMES
from eetrack.geometry.limbs import LIMB_NAMES
from eetrack.inference.run_state import TrackResult
from eetrack.inference.tracker import TrackConfig
from eetrack.io.calibration import calibration_digest
from eetrack.io.npzfile import read_arrays
from eetrack.io.owned_folder import FolderClaim, claim_folder
from eetrack.io.safe_write import WriteError
from eetrack.reporting import overlays, plots
from eetrack.reporting.evaluation import summarise
from eetrack.shapes import check_shape

#: the kinds of eetrack folder a tracking run replaces (``--overwrite``): its own outputs, never
#: a sequence folder (imported or synthesized) or a demo's
OUTPUT_KINDS = ("track",)

__all__ = ["OutputError", "check_output_folder", "complete_report", "evaluate_result",
           "load_joints", "read_joints", "read_report", "release_output_folder", "sequence_fields",
           "write_files", "write_outputs"]


class OutputError(WriteError):
    """An output location that cannot be used; the message names it."""


#: the output folders checked by :func:`check_output_folder` in this process, by absolute path
_CLAIMS: dict[str, FolderClaim] = {}


@atexit.register
def _release_all() -> None:
    """Drop the locks of runs that stopped before writing (an error, Ctrl-C)."""
    for claim in _CLAIMS.values():
        claim.release()
    _CLAIMS.clear()


def check_output_folder(out: Path, overwrite: bool = False, inputs=()) -> Path:
    """Check, before any work, that ``out`` can receive an output folder, and lock it.

    The rules are those of :func:`eetrack.io.owned_folder.claim_folder`: an absent or empty
    folder, or with ``overwrite`` an earlier eetrack output; never a folder of the user's, the
    working or home folder, an input or a folder holding one. The claim (and its lock) is kept
    for :func:`write_outputs` of the same ``out`` in this process, which replaces the folder
    only if it is still as checked.

    Parameters
    ----------
    out : Path
    overwrite : bool
        Allow replacing an earlier eetrack output.
    inputs : iterable of Path
        What the run reads (the sequence folder, a keypoints file): ``out`` may not hold them.

    Raises
    ------
    OutputError
        If ``out`` cannot be used (the message says why).
    """
    key = os.path.abspath(out)
    previous = _CLAIMS.pop(key, None)
    if previous is not None:
        previous.release()
    try:
        _CLAIMS[key] = claim_folder(out, overwrite, inputs, kinds=OUTPUT_KINDS)
    except WriteError as err:
        raise OutputError(str(err)) from None
    return Path(out)


def read_report(folder: Path) -> dict | None:
    """``folder``'s ``report.json`` as a mapping, or None where it is missing or unreadable."""
    try:
        report = json.loads((Path(folder) / "report.json").read_text())
    except (OSError, ValueError, RecursionError):
        return None
    return report if isinstance(report, dict) else None


def complete_report(folder: Path) -> dict | None:
    """The report of a complete run in ``folder`` (``"status": "complete"``), else None."""
    report = read_report(folder)
    return report if report is not None and report.get("status") == "complete" else None


def release_output_folder(out: Path) -> None:
    """Drop the claim of :func:`check_output_folder` on ``out`` (a run that stopped early)."""
    claim = _CLAIMS.pop(os.path.abspath(out), None)
    if claim is not None:
        claim.release()


def evaluate_result(joints: np.ndarray, frames: np.ndarray, groundtruth) -> dict:
    """HumanEva errors of tracked joints on the tracked frames (the initial frame excluded).

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
    frames : ndarray of shape (T,)
        Sequence frame of every row; row 0 is the initialisation frame.
    groundtruth : GroundTruth

    Returns
    -------
    dict
        :meth:`eetrack.reporting.evaluation.ErrorSummary.to_dict` plus the evaluated frames.
    """
    joints, frames = np.asarray(joints), np.asarray(frames)
    T = len(frames)
    if frames.shape != (T,) or T < 2 or joints.shape != (T, len(JOINT_NAMES), 3):
        raise OutputError(f"evaluate: joints of shape {joints.shape} and frames of shape "
                          f"{frames.shape} do not fit: expected (T, 15, 3) and (T,), T >= 2")
    if frames.min() < 0 or frames.max() >= groundtruth.n_frames:
        raise OutputError(f"evaluate: frames {frames.min()}..{frames.max()} lie outside the "
                          f"{groundtruth.n_frames} frames of the ground truth")
    tracked = frames[1:]
    summary = summarise(joints[1:], groundtruth.joints[tracked], groundtruth.valid[tracked])
    return {**summary.to_dict(), "evaluated_frames": [int(t) for t in tracked]}


def write_outputs(out: Path, sequence, config: TrackConfig, result: TrackResult,
                  figures: bool = True, write=None) -> dict:
    """Write the output folder of a tracking run and return the report.

    ``out`` is replaced only as :func:`check_output_folder` checked it (and only if it is still
    so); without that check here it may be new, empty or an earlier eetrack output, never a
    folder of other files or one holding the sequence.

    Parameters
    ----------
    out : Path
        Output folder (created).
    sequence : SequenceFolder
    config : TrackConfig
    result : TrackResult
    figures : bool
        Also draw the per-joint error bars, the error over time and the overlays.
    write : callable, optional
        ``write(folder, sequence, config, result, figures) -> report`` writes the files into
        the new folder (default :func:`write_files`, one person's run; the runs of several
        people: :mod:`eetrack.pipeline.people`).

    Returns
    -------
    dict
        The report (``report.json``).

    Raises
    ------
    OutputError
        If ``out`` cannot be used or written (a full disk: the message names it).
    eetrack.io.safe_write.WriteError
        If ``out`` changed during the run; the message names the folder holding the results.
    """
    out = Path(out)
    claim = _CLAIMS.pop(os.path.abspath(out), None)
    if claim is None:  # not checked before: an earlier eetrack output may be replaced
        try:
            claim = claim_folder(out, overwrite=True, inputs=[sequence.path], kinds=OUTPUT_KINDS)
        except WriteError as err:
            raise OutputError(str(err)) from None
    try:
        work = claim.new_folder(OUTPUT_KINDS[0])
        try:
            report = (write or write_files)(work, sequence, config, result, figures)
        except OSError as err:  # a full disk, a file too large: name the folder
            if err.filename is not None:
                raise
            raise OutputError(f"{out}: cannot be written: {err.strerror or err}") from None
        claim.put_in_place(work)
    finally:
        claim.discard()
        claim.release()
    return report


def sequence_fields(sequence, out: Path) -> dict:
    """How ``report.json`` in ``out`` records its sequence, for the exports and the viewer.

    ``"sequence"`` absolute (found from any working folder), ``"sequence_from_output"`` (found
    when both were moved together; ``out`` may be the folder written beside the final one under
    a temporary name: same parent, same relative path) and ``"fps"`` (the rate where the
    sequence is gone).
    """
    where = sequence.path.absolute()
    return {"sequence": str(where), "sequence_from_output": os.path.relpath(where, out.absolute()),
            "fps": float(sequence.fps)}


def write_files(out: Path, sequence, config: TrackConfig, result: TrackResult,
                figures: bool) -> dict:
    """Every file of one run's output folder into ``out``; ``report.json`` (complete) last."""
    extra = {} if result.limbs is None else {"end_effectors": result.limbs}
    np.savez(out / "joints.npz", joints=result.joints, frames=result.frames,
             joint_names=np.array(JOINT_NAMES), poses=result.poses, **extra)
    save_config(config, out / "config.toml")
    report = {
        "method": config.method,
        **sequence_fields(sequence, out),
        "configuration": to_dict(config),
        "particles": result.particles,
        "layers": config.n_layers,
        "frames": [int(t) for t in result.frames],
        "sequence_frames": int(sequence.n_frames),
        "cameras": sequence.camera_names,
        "calibration_sha256": calibration_digest(sequence.path),
        "foreground_gating": result.foreground is not None,
        "foreground": result.foreground,
        "refinement": result.refinement,
        "seconds_per_frame": float(np.mean(result.seconds_per_frame)),
        # a first run also compiles numba's kernels in its first tracked frame
        "seconds_first_frame": float(result.seconds_per_frame[0]),
        "seconds_per_frame_median": float(np.median(result.seconds_per_frame)),
        "threads": int(result.threads),
        "likelihood_evaluations_per_frame": float(np.mean(result.evaluations_per_frame)),
        "pose_likelihood_evaluations_per_frame": float(np.mean(
            result.evaluations_per_frame - result.limb_evaluations_per_frame)),
        "limb_likelihood_evaluations_per_frame": float(np.mean(
            result.limb_evaluations_per_frame)),
        "left_right_swaps": result.swaps,
        "limb_fusion_rate": ({} if result.limbs_fused is None else
                             dict(zip(LIMB_NAMES, result.limbs_fused.mean(axis=0).tolist(),
                                      strict=True))),
        "body_lengths_m": result.shape.lengths,
        "body_radii_m": {k: list(v) for k, v in result.shape.radii.items()},
        "start": result.start,
        "keypoints": result.keypoints,
        "lost_frames": [int(f) for f in result.recovered_frames],
        "limb_restarted_frames": [int(f) for f in result.limb_restarted_frames],
    }
    if getattr(sequence, "time_offsets", None):  # eetrack track --offsets
        covered = sequence.covered_frames
        report["time_offsets"] = {"offsets": dict(sequence.time_offsets),
                                  "frames_every_camera_sees": [covered.start, covered.stop]}
    if result.health_mm is not None:
        report["keypoint_disagreement_mm"] = [None if not np.isfinite(h) else float(h)
                                              for h in result.health_mm]
    gt = sequence.groundtruth
    if gt is not None:
        report.update(evaluate_result(result.joints, result.frames, gt))
    if figures:
        if gt is not None:
            plots.per_joint_error_bars({config.method: report["per_joint_error_mm"]},
                                       out / "per_joint_error.png",
                                       title="Mean 3D joint error (Fig. 5)")
            per_frame = np.array([np.nan if v is None else v
                                  for v in report["per_frame_error_mm"]])
            plots.error_over_time(result.frames[1:], {config.method: per_frame},
                                  out / "error_over_time.png", threshold_mm=150.0)
        overlays.save_overlays(sequence, result.joints, result.frames, result.shape,
                               out / "overlays", groundtruth=gt)
    report["status"] = "complete"
    (out / "report.json").write_text(json.dumps(report, indent=2))
    return report


def read_joints(path, error: type[Exception] = OutputError) -> dict[str, np.ndarray]:
    """The arrays of a ``joints.npz`` of ``eetrack track``, checked: the one reader of the file.

    The file holds the initialisation frame and at least one tracked frame (T >= 2), at
    increasing frames >= 0; ``joint_names``, where present, are the 15 joints of
    docs/conventions.md in any order (the joints are returned in that order).

    Parameters
    ----------
    path : str or Path
        The ``joints.npz``.
    error : type of Exception
        The error raised (the caller's user-facing type).

    Returns
    -------
    dict
        ``frames`` (T,) int64, ``joints`` (T, 15, 3) float64 and, where the file has them, the
        limb filters' ``end_effectors`` (T, 4, 2, 3) float64.

    Raises
    ------
    error
        Naming the file when it is missing, unreadable or not of a tracking run.
    """
    path = Path(path)
    if not path.is_file():
        raise error(f"{path} does not exist: is {path.parent} an eetrack output folder?")
    arrays = read_arrays(path, error)  # shapes checked before anything is allocated
    missing = [k for k in ("joints", "frames") if k not in arrays]
    if missing:
        raise error(f"{path}: missing array(s) {missing} (found {sorted(arrays)}): not "
                    "the joints.npz of `eetrack track`")
    joints, frames = arrays["joints"], arrays["frames"]
    T = len(frames)
    if (frames.shape != (T,) or T < 2 or not np.issubdtype(frames.dtype, np.integer)
            or joints.shape != (T, len(JOINT_NAMES), 3)
            or not np.issubdtype(joints.dtype, np.floating)):
        raise error(f"{path}: joints {joints.dtype} {joints.shape} and frames "
                    f"{frames.dtype} {frames.shape}: expected floats (T, 15, 3) and "
                    "integers (T,), T >= 2")
    if frames.min() < 0 or np.any(np.diff(frames) <= 0):
        raise error(f"{path}: frames must be increasing and >= 0, got "
                    f"{frames[:10].tolist()}{' ...' if T > 10 else ''}")
    names = tuple(str(n) for n in arrays.get("joint_names", JOINT_NAMES))
    if sorted(names) != sorted(JOINT_NAMES):
        raise error(f"{path}: joint_names must be the 15 joints {list(JOINT_NAMES)} of "
                    f"docs/conventions.md in any order, got {list(names)}")
    out = {"frames": frames.astype(np.int64),
           "joints": np.asarray(joints, dtype=np.float64)[:, [names.index(n)
                                                              for n in JOINT_NAMES]]}
    if "end_effectors" in arrays:
        out["end_effectors"] = check_shape(
            np.asarray(arrays["end_effectors"], dtype=np.float64), (T, len(LIMB_NAMES), 2, 3),
            "end_effectors", where=str(path), error=error)
    return out


def load_joints(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """Joints and frames of an output folder (:func:`read_joints` of its ``joints.npz``).

    Returns
    -------
    joints : ndarray of shape (T, 15, 3)
    frames : ndarray of shape (T,) int
        Increasing sequence frames, T >= 2 (the first is the initialisation frame).

    Raises
    ------
    OutputError
        Naming ``joints.npz`` when it is missing, unreadable or not of a tracking run.
    """
    arrays = read_joints(Path(out) / "joints.npz")
    return arrays["joints"], arrays["frames"]
