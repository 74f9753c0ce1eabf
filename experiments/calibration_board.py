"""How accurate `eetrack calibrate board` is on ChArUco boards rendered into known cameras.

    python experiments/calibration_board.py [--seeds 2 3 4] [--poses 80] [--size 1280x720]
        [--board charuco:8x6:0.08:0.06:5X5_100] [--work runs/calibration_board]

Per seed, :func:`eetrack.synthetic.board.board_scene` places 4 cameras (each its own focal
length, principal point and lens distortion) in the corners of a 6 x 6 m room and ``--poses``
board poses, most for one camera, a quarter for a pair of neighbours, none for all; every
camera's images are rendered into ``--work/seed<N>/<camera>/`` (kept: a second run only
calibrates), calibrated exactly as the command does (:func:`eetrack.calibration.board.
calibrate_board`) and compared with the truth after a similarity alignment of the camera
centres (:func:`eetrack.geometry.alignment.camera_errors`). Prints one line per camera and
seed, then the worst camera of every seed against the targets of issue 31.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from eetrack.calibration.board import calibrate_board
from eetrack.calibration.detect import detect_camera
from eetrack.geometry.alignment import camera_errors
from eetrack.geometry.boards import parse_board
from eetrack.synthetic.board import board_scene, render_board, subpixel_rays

TARGETS = {"focal_pct": 0.5, "principal_px": 2.0, "centre_mm": 5.0, "rotation_deg": 0.2,
           "rms_px": 0.5}


def _render(folder: Path, scene, rng) -> list[Path]:
    folders = []
    for cam in scene.cameras:
        out = folder / cam.name
        folders.append(out)
        if out.is_dir() and len(list(out.glob("*.png"))) == len(scene.poses):
            continue
        out.mkdir(parents=True, exist_ok=True)
        rays = subpixel_rays(cam)
        for k, pose in enumerate(scene.poses):
            cv2.imwrite(str(out / f"{k:06d}.png"), render_board(cam, scene.board, pose, rng,
                                                                rays=rays))
    return folders


def run_seed(seed: int, args) -> dict:
    board = parse_board(args.board)
    rng = np.random.default_rng(seed)
    w, h = (int(v) for v in args.size.split("x"))
    scene = board_scene(board, rng, n_poses=args.poses, size=(w, h))
    start = time.perf_counter()
    folders = _render(args.work / f"seed{seed}", scene, rng)
    detections = [detect_camera(f, board) for f in folders]
    seen = np.zeros(args.poses, int)
    for d in detections:
        seen[d.frames] += 1
    cal = calibrate_board(detections, board)
    errors = camera_errors(cal.cameras, scene.cameras)
    print(f"seed {seed}: {args.poses} poses, seen by 0/1/2/3+ cameras: "
          f"{[int(np.sum(seen == k)) for k in (0, 1, 2)] + [int(np.sum(seen >= 3))]}; "
          f"{time.perf_counter() - start:.0f} s")
    for i, cam in enumerate(cal.cameras):
        print(f"  {cam.name}: focal {errors['focal_pct'][i]:+.3f} %  principal point "
              f"{errors['principal_px'][i]:.2f} px  centre {errors['centre_mm'][i]:.2f} mm  "
              f"rotation {errors['rotation_deg'][i]:.3f} deg  RMS "
              f"{cal.bundle.rms_camera[cam.name]:.3f} px")
    return {"focal_pct": np.abs(errors["focal_pct"]).max(),
            "principal_px": errors["principal_px"].max(),
            "centre_mm": errors["centre_mm"].max(), "rotation_deg": errors["rotation_deg"].max(),
            "rms_px": max(cal.bundle.rms_camera.values())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--poses", type=int, default=80)
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--board", default="charuco:8x6:0.08:0.06:5X5_100")
    parser.add_argument("--work", type=Path, default=Path("runs/calibration_board"))
    args = parser.parse_args()
    rows = {seed: run_seed(seed, args) for seed in args.seeds}
    keys = list(TARGETS)
    print("\nworst camera per seed (target):")
    print(f"{'seed':>6} " + " ".join(f"{k + f' ({TARGETS[k]:g})':>20}" for k in keys))
    for seed, row in rows.items():
        print(f"{seed:>6} " + " ".join(f"{row[k]:>20.3f}" for k in keys))
    met = all(row[k] <= TARGETS[k] for row in rows.values() for k in keys)
    print(f"all targets met: {'yes' if met else 'no'}")


if __name__ == "__main__":
    main()
