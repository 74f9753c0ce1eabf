"""What a board calibration prints, its text report and the metadata of the file it writes."""

from __future__ import annotations

from datetime import date

import numpy as np

from eetrack import __version__
from eetrack.calibration.board import BoardCalibration, world_frame_text

__all__ = ["calibration_metadata", "report_text", "summary_lines"]


def summary_lines(cal: BoardCalibration) -> list[str]:
    """One line per camera (``<name> RMS <x> px``), then one per pair of cameras sharing views."""
    b = cal.bundle
    lines = [f"{name} RMS {b.rms_camera[name]:.3f} px ({cal.views[name]} views)"
             for name in (c.name for c in cal.cameras)]
    lines += [f"{a}-{c} RMS {rms:.3f} px ({cal.shared[(a, c)]} shared views)"
              for (a, c), rms in b.rms_pair.items()]
    return lines


def calibration_metadata(cal: BoardCalibration) -> dict:
    """The ``[metadata]`` table of eetrack's ``calibration.toml`` for a board calibration."""
    return {
        "method": "board",
        "board": cal.board.spec,
        "world_frame": world_frame_text(cal.reference_frame, cal.cameras[0].name, cal.floor),
        "reference_frame": int(cal.reference_frame),
        "floor": bool(cal.floor),
        "rms_px": round(cal.bundle.rms, 4),
        "rms_camera_px": {n: round(v, 4) for n, v in cal.bundle.rms_camera.items()},
        "eetrack": __version__,
        "date": date.today().isoformat(),
    }


def report_text(cal: BoardCalibration, command: str = "") -> str:
    """The reprojection report: per camera its intrinsics and errors, per pair, the world frame.

    Parameters
    ----------
    cal : BoardCalibration
    command : str
        The command line that made it (stated at the top).
    """
    b = cal.bundle
    out = ["eetrack board calibration", f"date: {date.today().isoformat()}"]
    if command:
        out.append(f"command: {command}")
    out += [f"board: {cal.board.spec}",
            f"world frame: {world_frame_text(cal.reference_frame, cal.cameras[0].name, cal.floor)}",
            f"frames with the board: {len(cal.frames)}; overall RMS {b.rms:.3f} px",
            f"bundle adjustment: {b.message} ({b.nfev} evaluations)", "", "cameras:"]
    for cam, single in zip(cal.cameras, cal.single, strict=True):
        k1, k2, p1, p2 = cam.dist[:4]
        out.append(
            f"  {cam.name}: {cam.width}x{cam.height}, fx {cam.K[0, 0]:.2f} fy {cam.K[1, 1]:.2f} "
            f"cx {cam.K[0, 2]:.2f} cy {cam.K[1, 2]:.2f} px, k1 {k1:.5f} k2 {k2:.5f} "
            f"p1 {p1:.6f} p2 {p2:.6f}")
        c = cam.centre
        dropped = (f", dropped as outliers: frames {single.views_dropped}"
                   if single.views_dropped else "")
        out.append(
            f"    centre ({c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f}) m; {cal.views[cam.name]} views; "
            f"RMS {b.rms_camera[cam.name]:.3f} px (alone: {single.rms_px:.3f} px from "
            f"{single.views_used} views, focal known to {100 * single.focal_std:.2f} %{dropped})")
    out += ["", "pairs (RMS over the views both cameras share):"]
    out += [f"  {a}-{c}: {rms:.3f} px, {cal.shared[(a, c)]} shared views"
            for (a, c), rms in b.rms_pair.items()]
    err = np.linalg.norm(b.pose_residuals, axis=1)
    out += ["", "reprojection errors over all corners: "
            f"median {np.median(err):.3f} px, 95 % {np.percentile(err, 95):.3f} px, "
            f"max {err.max():.3f} px", ""]
    return "\n".join(out)
