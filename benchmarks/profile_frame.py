"""Where a frame's time goes, per method, and the whole tracker's evaluation rate.

    python benchmarks/profile_frame.py [--methods apf4000 ee real] [--threads 1 2] [--frames 6]
                                        [--baseline OLD_CHECKOUT] [--repeat N] [--json OUT.json]
                                        [--sequence SEQ]

Methods: ``apf4000`` is the comparison with PARSEC bodytrack of issue #10 (an annealed particle
filter of 4000 particles x 5 layers on 4 cameras at 640x480, 80,000 camera-view evaluations per
frame); ``pf``, ``apf`` and ``ee`` are the tracker's defaults on 3 cameras at 640x480. ``real``
is what a user runs on a recording: ``apf`` at its defaults with ``--init auto`` on the sequence
folder ``--sequence`` (one with 2D keypoints, e.g. ``runs/pose2sim/sequence`` that
``experiments/pose2sim_balancing.py`` imports from ``../shared/data``): the keypoint term and
the video decoding are then in the split (and the silhouette term where the automatic foreground
stays on; on that trial it switches itself off), and no error is measured.

For every method and thread count the script runs the tracker twice on a synthetic walk (for
``real``: on ``--sequence``) in a fresh subprocess (the first tracked frames compile or load
numba's cache and are not counted). The subprocess is bound to as many cores as it has numba
threads (on Linux), before any thread pool starts, so that "1 thread" is one core also for
OpenCV's and OpenBLAS's own pools (an older tree that does not size them still gets one core):

1. timed, no profiler: seconds per frame, camera-view evaluations per frame and per second, peak
   resident memory of the process;
2. under cProfile: the frame's time split into stages, from the cumulative times of the functions
   that implement them (a stage nested in another is subtracted from it). "other" is what no stage
   claims: Python glue, the filters' bookkeeping, the profiler's own overhead.

With ``--baseline DIR`` (a checkout of an older commit, e.g. ``git worktree add /tmp/old
4fdb7f4``), every row is also run with ``PYTHONPATH=DIR/src`` in the same session, and the
speed-ups are printed as ratios of runs made side by side.

The machine's speed can drift by more than a change's effect between runs (on the shared 2-core
machine of docs/performance.md by up to 1.6x). ``--repeat N`` runs every row N times, the two trees
interleaved, and prints the median s/frame, the median and the range of the side-by-side
speed-ups, and the stage split of the repeat whose speed-up is the median.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from statistics import median

#: stage -> the calls it is made of: (file suffix, function, caller or None for any caller);
#: the stages are disjoint (no call counted in one is inside a call counted in another)
STAGES: dict[str, list[tuple[str, str, tuple[str, str] | None]]] = {
    "features (decode, Canny, D^I, mask)": [("observation/features.py", "__call__", None)],
    "point sets near the body": [("observation/image_model.py", "for_frame", None)],
    "forward kinematics": [("geometry/body.py", "forward_kinematics", None)],
    "projection (pose)": [("geometry/projection.py", "project_parts",
                           ("observation/image_model.py", "errors"))],
    "chamfer eq. 4 (pose)": [("observation/chamfer.py", "chamfer_errors",
                              ("observation/image_model.py", "errors"))],
    "silhouette term": [("observation/silhouette.py", "silhouette_errors", None)],
    "keypoint term": [("observation/keypoint_term.py", "__call__", None)],
    "motion model (pose)": [("motion/random_walk.py", "propagate", None),
                            ("motion/prior.py", "propagate", None)],
    "annealing exponent + resampling": [("inference/filters.py", "annealing_exponent", None),
                                        ("inference/filters.py", "_indices_from_uniforms",
                                         None)],
    "limbs: visibility (Fig. 4)": [("geometry/limbs.py", "limb_visibility", None)],
    "limbs: edge attribution": [("observation/limb_energy.py", "limb_edge_points", None)],
    "limbs: projection": [("geometry/limbs.py", "limb_projection", None)],
    "limbs: chamfer d_c": [("observation/chamfer.py", "chamfer_errors",
                            ("inference/endeffectors.py", "energy"))],
    "limbs: patches + eigen-template d_a": [("observation/limb_energy.py",
                                             "appearance_energies", None)],
    "limbs: dynamics eq. 9": [("motion/limb_dynamics.py", "propagate_limb", None)],
    "end-effector term P(g|x), eq. 5": [("inference/limb_constraint.py",
                                          "kinematic_log_likelihood", None)],
    "fusion": [("inference/fusion.py", "joint_spread", None),
               ("inference/fusion.py", "fuse_end_effectors", None)],
}

METHODS = {  # name -> (TrackConfig keywords, cameras of the synthetic walk; None: --sequence)
    "apf4000": ({"method": "apf", "particles": 4000, "layers": 5}, 4),
    "pf": ({"method": "pf"}, 3),
    "apf": ({"method": "apf"}, 3),
    "ee": ({"method": "ee"}, 3),
    "real": ({"method": "apf", "init": "auto"}, None),
}

CHILD = r"""
import json, os, sys
args = json.loads(sys.argv[1])
if hasattr(os, "sched_setaffinity"):  # as many cores as threads, before any thread pool starts
    os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:args["threads"]])
import cProfile, pstats, resource
import numba
import numpy as np
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder
numba.set_num_threads(args["threads"])
seq = SequenceFolder.open(args["sequence"])
config = TrackConfig(**args["config"])
track(seq, config, range(args["warm"]))  # compile / load numba's cache
frames = range(args["frames"])
result = track(seq, config, frames)
err = None if seq.groundtruth is None else float(np.linalg.norm(
    result.joints[1:] - seq.groundtruth.joints[1:args["frames"]], axis=-1).mean() * 1000)
out = {"seconds_per_frame": float(result.seconds_per_frame.mean()),
       "evaluations_per_frame": float(result.evaluations_per_frame.mean()),
       "error_mm": err, "cameras": len(seq.cameras),
       "size": "x".join(str(v) for v in seq.cameras[0].size)}
profile = cProfile.Profile()
profile.enable()
profiled = track(seq, config, frames)
profile.disable()
out["profiled_seconds"] = float(profiled.seconds_per_frame.sum())  # the frames, not the start
out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
stats = pstats.Stats(profile).stats
out["functions"] = {
    f"{f}:{name}": [ct, {f"{cf}:{cn}": e[3] for (cf, _, cn), e in callers.items()}]
    for (f, _, name), (_, _, _, ct, callers) in stats.items()}
print("RESULT " + json.dumps(out))
"""


def _matches(key: str, suffix: str, name: str) -> bool:
    path, _, fn = key.rpartition(":")
    return fn == name and path.endswith(suffix)


def stage_split(run: dict, n_frames: int) -> dict[str, float]:
    """Seconds per tracked frame of every stage, and ``other`` (the rest of the frame)."""
    per_frame = {}
    for stage, calls in STAGES.items():
        total = 0.0
        for suffix, name, caller in calls:
            for key, (ct, callers) in run["functions"].items():
                if not _matches(key, suffix, name):
                    continue
                if caller is None:
                    total += ct
                else:
                    total += sum(c for k, c in callers.items() if _matches(k, *caller))
        per_frame[stage] = total / n_frames
    per_frame["other (glue, bookkeeping, profiler)"] = max(
        run["profiled_seconds"] / n_frames - sum(per_frame.values()), 0.0)
    return per_frame


def run_child(src: str | None, sequence: Path, config: dict, threads: int, frames: int) -> dict:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "NUMBA_NUM_THREADS": str(max(threads, 1))}
    if src is not None:
        env["PYTHONPATH"] = str(Path(src) / "src")
    args = {"sequence": str(sequence), "config": config, "threads": threads, "frames": frames,
            "warm": 2}
    done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(args)], env=env,
                          capture_output=True, text=True, check=False)
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"profile run failed:\n{done.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def _sequence(root: Path, cameras: int, frames: int) -> Path:
    from eetrack.synthetic.sequences import synthesize

    path = root / f"walk_{cameras}cams_{frames}"
    if not path.exists():
        synthesize(path, n_frames=frames, n_cameras=cameras, seed=7)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--methods", nargs="+", default=["apf4000", "ee"], choices=METHODS)
    parser.add_argument("--threads", nargs="+", type=int, default=[1])
    parser.add_argument("--frames", type=int, default=6, help="tracked frames per run (>= 3)")
    parser.add_argument("--baseline", help="an older checkout to compare with, side by side")
    parser.add_argument("--data", help="keep the synthetic sequences here")
    parser.add_argument("--repeat", type=int, default=1,
                        help="run every row this many times, the trees interleaved (>= 1)")
    parser.add_argument("--json", help="write every measurement here")
    parser.add_argument("--sequence", help="the sequence folder of method real")
    args = parser.parse_args()
    if args.repeat < 1 or args.frames < 3:
        parser.error("--repeat must be >= 1 and --frames >= 3")
    if "real" in args.methods and not (args.sequence and Path(args.sequence).is_dir()):
        parser.error("method real needs --sequence SEQ, a sequence folder with 2D keypoints")
    trees = [("before", args.baseline), ("now", None)] if args.baseline else [("now", None)]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.data or tmp)
        root.mkdir(parents=True, exist_ok=True)
        for method in args.methods:
            config, cameras = METHODS[method]
            sequence = (Path(args.sequence) if cameras is None
                        else _sequence(root, cameras, args.frames + 1))
            for threads in args.threads:
                for repeat in range(args.repeat):  # the machine drifts: interleave the trees
                    for label, src in trees:
                        run = run_child(src, sequence, config, threads, args.frames)
                        run.update(method=method, threads=threads, tree=label, repeat=repeat,
                                   stages=stage_split(run, args.frames - 1))
                        del run["functions"]
                        results.append(run)
                        print(f"{method} {threads} thread(s) {label} (run {repeat + 1}): "
                              f"{run['seconds_per_frame']:.3f} s/frame", file=sys.stderr)
    _print(results)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


def _median_runs(results: list[dict]) -> tuple[list[dict], dict]:
    """Per (method, threads, tree): the run of median s/frame, and the side-by-side speed-ups.

    Returns
    -------
    rows : list of dict
        One run per (method, threads, tree), with ``seconds_per_frame`` the median over its
        repeats. With a baseline, the runs of both trees are those of the repeat whose speed-up
        is the median (the lower middle one for an even count), so that their stage splits
        were measured side by side.
    speedups : dict
        (method, threads) -> the speed-ups of the repeats, in run order.
    """
    groups: dict[tuple, dict[int, dict]] = {}
    for r in results:
        groups.setdefault((r["method"], r["threads"]), {}).setdefault(r["repeat"], {})[
            r["tree"]] = r
    rows, speedups = [], {}
    for key, repeats in groups.items():
        order = sorted(repeats)
        if all("before" in repeats[i] for i in order):
            ratios = [repeats[i]["before"]["seconds_per_frame"]
                      / repeats[i]["now"]["seconds_per_frame"] for i in order]
            speedups[key] = ratios
            pick = order[sorted(range(len(order)), key=ratios.__getitem__)[(len(order) - 1) // 2]]
        else:
            pick = None
        for tree in ("before", "now"):
            runs = [repeats[i][tree] for i in order if tree in repeats[i]]
            if not runs:
                continue
            if pick is not None:
                chosen = repeats[pick][tree]
            else:  # no speed-ups: the run of median s/frame
                by_time = sorted(runs, key=lambda run: run["seconds_per_frame"])
                chosen = by_time[(len(runs) - 1) // 2]
            rows.append({**chosen, "repeats": len(runs),
                         "seconds_per_frame": median(run["seconds_per_frame"] for run in runs)})
    return rows, speedups


def _print(results: list[dict]) -> None:
    rows, speedups = _median_runs(results)
    print("\nWhole tracker (s/frame without the profiler, numba threads as given; the median of "
          "the runs)")
    print("| method | cameras | image | threads | tree | runs | s/frame | evaluations/frame "
          "| evaluations/s | peak RSS MiB | error mm |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        rate = r["evaluations_per_frame"] / r["seconds_per_frame"]
        error = "-" if r["error_mm"] is None else f"{r['error_mm']:.1f}"
        print(f"| {r['method']} | {r['cameras']} | {r['size']} | "
              f"{r['threads']} | {r['tree']} | {r['repeats']} | {r['seconds_per_frame']:.3f} | "
              f"{r['evaluations_per_frame']:,.0f} | {rate:,.0f} | {r['peak_rss_mib']:.0f} | "
              f"{error} |")
    for (method, threads), ratios in speedups.items():
        runs = ", ".join(f"{x:.2f}x" for x in ratios)
        print(f"speed-up {method}, {threads} thread(s): median {median(ratios):.2f}x "
              f"(range {min(ratios):.2f}-{max(ratios):.2f}x; runs side by side: {runs})")
    columns = [(r["method"], r["threads"], r["tree"]) for r in rows]
    print("\nWhere a frame's time goes (ms per frame, under cProfile; with a baseline, the "
          "repeat of median speed-up)")
    print("| stage | " + " | ".join(f"{m} {t}T {tree}" for m, t, tree in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for stage in rows[0]["stages"]:
        cells = [f"{1000 * r['stages'][stage]:.0f}" for r in rows]
        if any(c != "0" for c in cells):
            print(f"| {stage} | " + " | ".join(cells) + " |")
    print("| total | " + " | ".join(f"{1000 * sum(r['stages'].values()):.0f}"
                                    for r in rows) + " |")


if __name__ == "__main__":
    main()
