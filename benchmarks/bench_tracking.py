"""Benchmark: chamfer likelihood throughput and tracker speed, 3 cameras at 640x480.

    python benchmarks/bench_tracking.py [--frames 20] [--out DIR]

Prints two tables:
1. particle-camera likelihood evaluations per second (projection + occlusion + both chamfer
   terms of eq. 4) at P = 200, 1000, 5000, with the slow reference's rate for comparison;
2. seconds per frame of PF and APF at their default settings on a synthetic walk, with the
   likelihood evaluations per frame and the peak memory of the run (tracemalloc, NumPy
   allocations included).
The first timed call of each kernel is excluded (numba compiles or loads its cache).
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from eetrack.body import forward_kinematics
from eetrack.datasets.sequence import Sequence
from eetrack.datasets.synthetic import synthesize
from eetrack.features import FeatureExtractor
from eetrack.inverse_kinematics import pose_from_joints
from eetrack.likelihoods import chamfer_error_reference, chamfer_errors, select_edge_points
from eetrack.motion import RandomWalk
from eetrack.render import contour_points, default_template, project_parts
from eetrack.tracking import TrackConfig, body_shape_for, track


def likelihood_rates(seq: Sequence, repeats: int = 3) -> list[tuple]:
    """Evaluations per second of the vectorised kernel and of the reference, per P."""
    config = TrackConfig()
    gt = seq.groundtruth
    shape = body_shape_for(seq, gt.joints[0])
    x0, _ = pose_from_joints(gt.joints[1], shape)
    feats = FeatureExtractor(seq, config.features)(1)
    template = default_template()
    radii = shape.radii_array()
    proj0 = project_parts(forward_kinematics(x0[None], shape), radii, seq.cameras)
    xy, vis = contour_points(proj0, template)
    edges = [select_edge_points(feats.edges[c], xy[0, c][vis[0, c]], 15.0, 80)
             for c in range(len(seq.cameras))]
    walk = RandomWalk(config.dynamics, shape, seq.fps)
    rng = np.random.default_rng(0)
    rows = []
    for P in (200, 1000, 5000):
        particles = walk.propagate(np.repeat(x0[None], P, 0), 3.0, rng)
        times = []
        for _ in range(repeats + 1):
            start = time.perf_counter()
            proj = project_parts(forward_kinematics(particles, shape), radii, seq.cameras)
            chamfer_errors(proj, template, feats.distance, edges, 25.0)
            times.append(time.perf_counter() - start)
        best = min(times[1:])
        rows.append((P, P * len(seq.cameras) / best))
    start = time.perf_counter()
    n_ref = 3
    for p in range(n_ref):
        chamfer_error_reference(proj, template, p, 0, feats.distance[0], edges[0], 25.0)
    ref_rate = n_ref / (time.perf_counter() - start)
    return rows, ref_rate


def tracker_rows(seq: Sequence, n_frames: int) -> list[tuple]:
    rows = []
    for method in ("pf", "apf"):
        config = TrackConfig(method=method)
        tracemalloc.start()
        result = track(seq, config, range(n_frames))
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        err = np.linalg.norm(result.joints[1:] - seq.groundtruth.joints[1:n_frames],
                             axis=-1).mean() * 1000
        rows.append((method, config.n_particles, config.layers if method == "apf" else 1,
                     float(np.mean(result.seconds_per_frame)),
                     float(np.mean(result.evaluations_per_frame)), peak / 2**20, err))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--out", help="keep the synthetic sequence here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.out or tmp) / "bench_sequence"
        if not path.exists():
            synthesize(path, n_frames=args.frames, n_cameras=3, seed=7)
        seq = Sequence.open(path)
        rows, ref_rate = likelihood_rates(seq)
        print("\nChamfer likelihood, 3 cameras 640x480 (particle-camera evaluations / s)")
        print(f"{'P':>6} {'evals/s':>12} {'x reference':>12}")
        for P, rate in rows:
            print(f"{P:>6} {rate:>12,.0f} {rate / ref_rate:>12,.0f}")
        print(f"reference (depth buffers + rasterised EDT): {ref_rate:,.1f} evals/s")
        print(f"\nTracker on a {args.frames}-frame synthetic walk, default settings")
        print(f"{'method':>6} {'particles':>9} {'layers':>6} {'s/frame':>8} {'evals/frame':>11} "
              f"{'peak MiB':>8} {'error mm':>8}")
        for method, P, L, spf, evals, mib, err in tracker_rows(seq, args.frames):
            print(f"{method:>6} {P:>9} {L:>6} {spf:>8.3f} {evals:>11,.0f} {mib:>8.1f} "
                  f"{err:>8.1f}")


if __name__ == "__main__":
    main()
