"""Accuracy of the baseline trackers on rendered walks (the foundation's acceptance numbers).

    python experiments/synthetic_accuracy.py [--seeds 0 1 2] [--frames 100] [--methods pf apf]
                                             [--out runs/synthetic_accuracy]

For every seed: render a walk with ``eetrack synth`` defaults (3 cameras, 640x480, 60 Hz), track it
from the ground truth of frame 0 with every method at its default settings (equal likelihood
budgets), and print one row per run plus the mean over seeds: mean joint error, worst frame,
pelvis-relative error, seconds per frame and likelihood evaluations per frame.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from eetrack.inference.tracker import TrackConfig
from eetrack.pipeline.run import run_sequence
from eetrack.synthetic.sequences import synthesize


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--methods", nargs="+", default=["pf", "apf"])
    parser.add_argument("--out", default="runs/synthetic_accuracy")
    args = parser.parse_args()
    out = Path(args.out)
    rows = []
    print(f"{'seed':>4} {'method':>6} {'mean mm':>8} {'worst mm':>8} {'rel mm':>7} "
          f"{'s/frame':>8} {'evals/frame':>11}")
    for seed in args.seeds:
        path = out / f"walk_{seed}"
        if not path.exists():
            synthesize(path, n_frames=args.frames, seed=seed)
        for method in args.methods:
            config = TrackConfig(method=method)
            report = run_sequence(path, config, out / f"track_{seed}_{method}", overwrite=True,
                                  frames=lambda n: range(min(n, args.frames)), figures=False,
                                  progress=False)
            row = (seed, method, report["mean_error_mm"], report["max_frame_error_mm"],
                   report["relative_mean_error_mm"], report["seconds_per_frame"],
                   report["likelihood_evaluations_per_frame"])
            rows.append(row)
            print(f"{row[0]:>4} {row[1]:>6} {row[2]:>8.1f} {row[3]:>8.1f} {row[4]:>7.1f} "
                  f"{row[5]:>8.3f} {row[6]:>11,.0f}", flush=True)
    for method in args.methods:
        mine = np.array([r[2:] for r in rows if r[1] == method], dtype=float)
        print(f"{'mean':>4} {method:>6} {mine[:, 0].mean():>8.1f} {mine[:, 1].max():>8.1f} "
              f"{mine[:, 2].mean():>7.1f} {mine[:, 3].mean():>8.3f} {mine[:, 4].mean():>11,.0f}")


if __name__ == "__main__":
    main()
