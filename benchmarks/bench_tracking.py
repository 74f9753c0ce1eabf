"""Benchmark: chamfer likelihood throughput and tracker speed, 3 cameras at 640x480.

    python benchmarks/bench_tracking.py [--frames 20] [--out DIR]

Prints two tables:
1. particle-camera likelihood evaluations per second at P = 200, 1000, 5000: the chamfer error
   of eq. (4) (forward kinematics, projection, occlusion, both terms) and the tracker's full
   observation (eq. 4 plus the silhouette term), with the ratio to the slow reference;
2. seconds per frame of PF, APF and EE (end-effectors, limb filters included) at their default
   settings on a synthetic walk, with the likelihood evaluations per frame and the peak memory
   of the run (tracemalloc, NumPy allocations included).
The first timed call of each kernel is excluded (numba compiles or loads its cache).
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from eetrack.geometry.projection import default_template, project_parts
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder, body_shape_for
from eetrack.motion.random_walk import RandomWalk
from eetrack.observation.image.chamfer import chamfer_errors
from eetrack.observation.image.chamfer_reference import chamfer_error_reference
from eetrack.observation.image.features import FeatureExtractor
from eetrack.observation.image.image_model import ImageObservation
from eetrack.observation.image.silhouette import interior_template
from eetrack.synthetic.sequences import synthesize


def frame_observation(seq: SequenceFolder) -> tuple:
    """Frame 1 of ``seq`` as the tracker's defaults observe it, for timing the likelihood.

    Returns
    -------
    config, walk, x0, features, template, image
        The default :class:`TrackConfig`, its random walk for the sequence's body, the state
        of frame 1's ground truth, frame 1's features (with the foreground mask), the default
        contour template and frame 1's :class:`ImageObservation`.
    """
    config = TrackConfig()
    gt = seq.groundtruth
    shape = body_shape_for(seq, gt.joints[0])
    walk = RandomWalk(config.dynamics, shape, seq.fps)
    extractor = FeatureExtractor(seq, config.features)
    feats = extractor(1)
    template = default_template()
    image = ImageObservation.for_frame(seq.cameras, shape, template, interior_template(), feats,
                                       gt.joints[1], config.chamfer, config.silhouette,
                                       config.features.max_distance_px)
    return config, walk, walk.initial_state(gt.joints[1]), feats, template, image


def likelihood_rates(seq: SequenceFolder, repeats: int = 3) -> tuple[list[tuple], float]:
    """Evaluations per second per P: chamfer (eq. 4) alone, and the tracker's full observation.

    Both include forward kinematics and the projection of the cones into the cameras.
    """
    config, walk, x0, feats, template, image = frame_observation(seq)
    rng = np.random.default_rng(0)
    radii = walk.shape.radii_array()
    rows = []
    for P in (200, 1000, 5000):
        particles = walk.propagate(np.repeat(x0[None], P, 0), 3.0, rng)

        def chamfer_only(particles=particles):
            proj = project_parts(walk.joints(particles), radii, seq.cameras)
            return chamfer_errors(proj, template, feats.distance, image.edge_points, 25.0,
                                  config.chamfer.edge_max_distance_px)

        def full(particles=particles):
            return image(walk.joints(particles))

        rates = []
        for fn in (chamfer_only, full):
            times = []
            for _ in range(repeats + 1):
                start = time.perf_counter()
                fn()
                times.append(time.perf_counter() - start)
            rates.append(P * len(seq.cameras) / min(times[1:]))  # the first call warms up
        rows.append((P, *rates))
    proj = project_parts(walk.joints(particles[:3]), radii, seq.cameras)
    start = time.perf_counter()
    for p in range(3):
        chamfer_error_reference(proj, template, p, 0, feats.distance[0], image.edge_points[0],
                                25.0, config.chamfer.edge_max_distance_px)
    ref_rate = 3 / (time.perf_counter() - start)
    return rows, ref_rate


def tracker_rows(seq: SequenceFolder, n_frames: int) -> list[tuple]:
    rows = []
    for method in ("pf", "apf", "ee"):
        config = TrackConfig(method=method)
        tracemalloc.start()
        result = track(seq, config, range(n_frames))
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        err = np.linalg.norm(result.joints[1:] - seq.groundtruth.joints[1:n_frames],
                             axis=-1).mean() * 1000
        rows.append((method, config.n_particles, config.n_layers,
                     float(np.mean(result.seconds_per_frame)),
                     float(np.mean(result.evaluations_per_frame)), peak / 2**20, err))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--out", help="keep the synthetic sequence here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.out or tmp) / "bench_sequence"
        if not path.exists():
            synthesize(path, n_frames=args.frames, n_cameras=3, seed=7)
        seq = SequenceFolder.open(path)
        rows, ref_rate = likelihood_rates(seq)
        print("\nLikelihood, 3 cameras 640x480: particle-camera evaluations per second")
        print("(forward kinematics and projection included; full = eq. 4 + silhouette term)")
        print(f"{'P':>6} {'eq. 4':>10} {'full':>10} {'eq. 4 / reference':>18}")
        for P, chamfer, full in rows:
            print(f"{P:>6} {chamfer:>10,.0f} {full:>10,.0f} {chamfer / ref_rate:>18,.0f}")
        print(f"slow reference (depth buffers + rasterised EDT): {ref_rate:,.1f} evals/s")
        print(f"\nTracker on a {args.frames}-frame synthetic walk, default settings")
        print(f"{'method':>6} {'particles':>9} {'layers':>6} {'s/frame':>8} {'evals/frame':>11} "
              f"{'peak MiB':>8} {'error mm':>8}")
        for method, P, L, spf, evals, mib, err in tracker_rows(seq, args.frames):
            print(f"{method:>6} {P:>9} {L:>6} {spf:>8.3f} {evals:>11,.0f} {mib:>8.1f} "
                  f"{err:>8.1f}")


if __name__ == "__main__":
    main()
