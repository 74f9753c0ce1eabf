"""The tracking output folder (docs/conventions.md): joints.npz, report.json, config.toml, plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from eetrack.geometry.body import JOINT_NAMES
from eetrack.geometry.limbs import LIMB_NAMES
from eetrack.inference.tracker import TrackConfig, TrackResult
from eetrack.io.configfile import save_config, to_dict
from eetrack.reporting import overlays, plots
from eetrack.reporting.evaluation import summarise

__all__ = ["evaluate_result", "load_joints", "write_outputs"]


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
    tracked = frames[1:]
    summary = summarise(joints[1:], groundtruth.joints[tracked], groundtruth.valid[tracked])
    return {**summary.to_dict(), "evaluated_frames": [int(t) for t in tracked]}


def write_outputs(out: Path, sequence, config: TrackConfig, result: TrackResult,
                  figures: bool = True) -> dict:
    """Write the output folder of a tracking run and return the report.

    Parameters
    ----------
    out : Path
        Output folder (created).
    sequence : SequenceFolder
    config : TrackConfig
    result : TrackResult
    figures : bool
        Also draw the per-joint error bars, the error over time and the overlays.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    extra = {} if result.limbs is None else {"end_effectors": result.limbs}
    np.savez(out / "joints.npz", joints=result.joints, frames=result.frames,
             joint_names=np.array(JOINT_NAMES), poses=result.poses, **extra)
    save_config(config, out / "config.toml")
    report = {
        "method": config.method,
        "sequence": str(sequence.path),
        "configuration": to_dict(config),
        "particles": config.n_particles,
        "layers": config.n_layers,
        "frames": [int(t) for t in result.frames],
        "cameras": sequence.camera_names,
        "foreground_gating": result.foreground,
        "seconds_per_frame": float(np.mean(result.seconds_per_frame)),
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
    }
    gt = sequence.groundtruth
    if gt is not None:
        report.update(evaluate_result(result.joints, result.frames, gt))
    (out / "report.json").write_text(json.dumps(report, indent=2))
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
    return report


def load_joints(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """Joints and frames of an output folder: (T, 15, 3), (T,)."""
    path = Path(out) / "joints.npz"
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: is {out} an eetrack output folder?")
    with np.load(path) as data:
        return data["joints"], data["frames"]
