"""Accuracy against cost of the tracker's budget settings, on the comparison's renders.

    NUMBA_NUM_THREADS=1 python benchmarks/budget_curve.py --name NAME [--set tuning|heldout|final]
        [--config '{"particles": 600, "coarse_fraction": 0.7}'] [--out runs/compare_pose2sim]

Tracks every render of a set of ``benchmarks/compare_pose2sim.py`` (rendered and detected
there once: ``OUT/sequences/<name>``) with the defaults updated by ``--config`` (the fields of
``[track]`` in a configuration file, as JSON; nested tables as objects), started from the
keypoints (``init = "auto"``, seed 0), as ``eetrack track`` runs them, and prints per render
the mean joint error against the ground truth (15 joints, frames 1 to T - 1), the worst frame,
the frames over 100 mm and the CPU seconds of the run (``time.process_time``: on one numba
thread, what the run costs whatever else the machine is doing). Then the means over the set,
also without its two-camera render, whose error moves by 10-30 mm from one seed to the next.
Writes ``OUT/budget/<name>_<set>.json``; ``--summary`` prints the table of every saved run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import compare_pose2sim as cmp
from eetrack.config.configfile import load_config
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder
from eetrack.reporting.evaluation import joint_errors_mm


def run_set(out: Path, name: str, which: str, overrides: dict) -> dict:
    """Track every render of the set ``which``; the scores per render."""
    config = load_config(TrackConfig, None, {"seed": 0, "init": "auto", **overrides})
    rows = {}
    for sequence in cmp.SETS[which]:
        folder = out / "sequences" / f"{sequence}_50f_640x480"
        if not (folder / "keypoints2d.npz").is_file():
            raise SystemExit(f"{folder}: not rendered and detected; run benchmarks/"
                             f"compare_pose2sim.py --set {which} first")
        with SequenceFolder.open(folder) as seq:
            cpu = time.process_time()
            result = track(seq, config, range(seq.n_frames))
            cpu = time.process_time() - cpu
            truth = seq.groundtruth.joints[result.frames]
        error = joint_errors_mm(result.joints, truth).mean(axis=1)[1:]
        rows[sequence] = {"mean_mm": float(error.mean()), "worst_mm": float(error.max()),
                          "over_100mm": int((error > 100).sum()), "cpu_s": cpu}
        print(f"{sequence:32s} {error.mean():6.1f} mm  worst {error.max():6.1f}  "
              f">100 mm {int((error > 100).sum()):3d}  {cpu:6.1f} CPU s", flush=True)
    return {"name": name, "set": which, "config": overrides, "rows": rows}


def _means(run: dict) -> tuple[float, float, int, float]:
    rows = run["rows"]
    many = [r["mean_mm"] for s, r in rows.items() if cmp.SEQUENCES[s][1] > 2]
    cpu = [r["cpu_s"] for r in rows.values()]
    return (float(np.mean([r["mean_mm"] for r in rows.values()])), float(np.mean(many)),
            sum(r["over_100mm"] for r in rows.values()),
            float("nan") if None in cpu else sum(cpu))


def summary(folder: Path) -> None:
    """The table of every saved run: means per set, with and without the 2-camera render."""
    print("| run | set | mean (mm) | without 2 cameras (mm) | frames > 100 mm | CPU s | config |")
    print("|---|---|---|---|---|---|---|")
    for path in sorted(folder.glob("*.json")):
        run = json.loads(path.read_text())
        mean, many, over, cpu = _means(run)
        print(f"| {run['name']} | {run['set']} | {mean:.1f} | {many:.1f} | {over} | {cpu:.0f} | "
              f"`{json.dumps(run['config'])}` |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", help="the run's name (its file: OUT/budget/NAME_SET.json)")
    parser.add_argument("--set", choices=list(cmp.SETS), default="tuning")
    parser.add_argument("--config", default="{}", help="overrides of the defaults, JSON")
    parser.add_argument("--out", type=Path, default=cmp.ROOT / "runs" / "compare_pose2sim")
    parser.add_argument("--summary", action="store_true", help="print the saved runs' table")
    args = parser.parse_args()
    folder = args.out / "budget"
    if args.summary:
        summary(folder)
        return
    if not args.name:
        parser.error("--name is required (or --summary)")
    run = run_set(args.out, args.name, args.set, json.loads(args.config))
    mean, many, over, cpu = _means(run)
    print(f"mean {mean:.1f} mm, without the 2-camera render {many:.1f} mm, {over} frames over "
          f"100 mm, {cpu:.0f} CPU s")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{args.name}_{args.set}.json").write_text(json.dumps(run, indent=1))


if __name__ == "__main__":
    main()
