"""Raw renders, no keypoints given: the default detector and each foreground, against the truth.

    python experiments/raw_renders.py [--out runs/raw_renders] [--frames 60]
        [--foregrounds auto median mask none]

Renders sequences the tracker's defaults were not tuned on (CMU walks of subjects 05 and 07 and a
procedural gait; 2, 3 and 4 cameras; a lens-distorted one), each from the shared mocap
(``../shared/data/mocap/cmu-walks``). Every run is :func:`eetrack.pipeline.run_sequence` with
``init = "auto"``: the keypoints and person masks come from BlazePose run on the images, the start
from their triangulation; the ground truth is used only for the score. Prints one row per
sequence and foreground (``[features] foreground``): mean and worst-frame joint error (mm), the
foreground the run used, frames lost and seconds per frame, then the mean per foreground.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from eetrack.config.configfile import load_config
from eetrack.inference.tracker import TrackConfig
from eetrack.io.keypoints import KEYPOINTS_FILE
from eetrack.io.person_masks import MASKS_FILE
from eetrack.pipeline.run import run_sequence
from eetrack.synthetic.sequences import synthesize_once

MOCAP = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap" / "cmu-walks"
#: name -> (motion file or None for a procedural gait, cameras, seed, distortion)
SEQUENCES = {
    "cmu05_3cams": ("005_01.bvh", 3, 11, False),
    "cmu07_2cams": ("007_03.bvh", 2, 12, False),
    "cmu07_4cams_distorted": ("007_06.bvh", 4, 13, True),
    "procedural_3cams": (None, 3, 14, False),
}


def render(out: Path, name: str, frames: int) -> Path:
    """The sequence ``name`` of :data:`SEQUENCES`, rendered once (no keypoints, no masks)."""
    motion, cameras, seed, distortion = SEQUENCES[name]
    return synthesize_once(out / name, None if motion is None else MOCAP / motion,
                           n_frames=frames, n_cameras=cameras, seed=seed, distortion=distortion,
                           progress=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/raw_renders"))
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--method", default="apf")
    parser.add_argument("--foregrounds", nargs="+", default=["auto", "median", "mask", "none"])
    args = parser.parse_args()
    rows, failed = [], []
    for name in SEQUENCES:
        seq = render(args.out / "sequences", name, args.frames)
        for stale in (KEYPOINTS_FILE, MASKS_FILE):  # detected by the first run of each
            (seq / stale).unlink(missing_ok=True)
        for foreground in args.foregrounds:
            config = load_config(TrackConfig, None, {"method": args.method, "init": "auto",
                                                     "features": {"foreground": foreground}})
            try:
                report = run_sequence(seq, config, args.out / "runs" / f"{name}_{foreground}",
                                      overwrite=True, figures=False, progress=False)
            except ValueError as err:  # a run that cannot start is a row of its own
                print(f"{name} {foreground}: failed: {err}", flush=True)
                failed.append((name, foreground, str(err)))
                continue
            rows.append((name, foreground, report))
            print(f"{name} {foreground}: {report['mean_error_mm']:.1f} mm", flush=True)
    print(f"\n{args.method}, {args.frames} frames, init auto (BlazePose keypoints and masks)")
    print("| sequence | foreground asked | used | mean (mm) | worst frame (mm) | lost | s/frame |")
    print("|---|---|---|---|---|---|---|")
    for name, foreground, r in rows:
        print(f"| {name} | {foreground} | {r.get('foreground')} | {r['mean_error_mm']:.1f} | "
              f"{r['max_frame_error_mm']:.1f} | {len(r['lost_frames'])} | "
              f"{r['seconds_per_frame']:.2f} |")
    for name, foreground, err in failed:
        print(f"| {name} | {foreground} | failed: {err} | | | | |")
    for foreground in args.foregrounds:
        errors = [r["mean_error_mm"] for _, f, r in rows if f == foreground]
        print(f"mean over sequences, foreground {foreground}: {np.mean(errors):.1f} mm")


if __name__ == "__main__":
    main()
