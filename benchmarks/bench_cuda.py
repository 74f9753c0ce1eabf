"""Benchmark: eq. (4) on the GPU (``[chamfer] backend = "cuda"``) against the CPU kernel.

    python benchmarks/bench_cuda.py [--frames 8] [--out DIR] [--quick]

Prints three tables (the GPU columns and the third table only where a CUDA GPU is usable;
without one the script says why):
1. camera-view evaluations per second of eq. (4) from the poses' joints (projection and
   chamfer; on the GPU both are in the kernel), 4 cameras at 640x480, for P = 1000 ... 64000
   particles, CPU (numba's threads) and GPU, with the largest difference of their values (the
   GPU rounds differently: fused multiply-adds);
2. what stays on the CPU: ``apf`` (5 layers, 4 cameras at 640x480) with the likelihood on and
   with both its terms switched off (``[chamfer] weight = 0``, ``[silhouette] weight_px = 0``),
   the seconds per frame that an infinitely fast GPU would leave (plus the projection, which
   the GPU path does not pay);
3. the tracker on a synthetic walk in 4 cameras at 1920x1080: ``ee`` at its defaults and
   ``apf`` (5 layers) at growing particle counts, CPU against GPU, in seconds per frame; the
   issue asks for ``ee``'s frames per second at 4 x 1080p and the largest particle count that
   runs at 30 frames per second.
The first timed call of each kernel is excluded (numba compiles or loads its cache).

``--quick`` runs every table at small sizes: 200 particles (``ee`` at its default), a 4-frame
walk for the first two tables and 3 frames at 480x270 for the third (``--frames`` is then
ignored). It checks in a few minutes that the script and the GPU path work, also under
numba-cuda's simulator (``NUMBA_ENABLE_CUDASIM=1 python tests/cuda_simulator.py
benchmarks/bench_cuda.py --quick``); its figures are not for reporting.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import get_num_threads

from bench_tracking import frame_observation  # the script's folder is on sys.path
from eetrack.geometry.projection import project_parts
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder
from eetrack.observation.image.chamfer import ChamferConfig, chamfer_errors
from eetrack.observation.image.cuda_backend import chamfer_errors_cuda, cuda_problem
from eetrack.observation.image.silhouette import SilhouetteConfig
from eetrack.synthetic.sequences import synthesize


def _best_time(fn, repeats: int = 3) -> tuple[float, np.ndarray]:
    """Best of ``repeats`` timed calls after one untimed one, and the last result."""
    result = fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return min(times), result


#: particle counts of the three tables, full and ``--quick``
KERNEL_PARTICLES = {False: (1000, 4000, 16000, 64000), True: (200,)}
SHARE_PARTICLES = {False: (1000, 4000, 16000), True: (200,)}
TRACKER_PARTICLES = {False: (1000, 2000, 4000, 8000, 16000), True: (200,)}


def kernel_rows(seq: SequenceFolder, gpu: bool, counts: tuple[int, ...]) -> list[tuple]:
    """(P, CPU evaluations/s, GPU evaluations/s or None, largest |GPU - CPU| px or None)."""
    config, walk, x0, feats, template, image = frame_observation(seq)
    rng = np.random.default_rng(0)
    rows = []
    radii = walk.shape.radii_array()
    for P in counts:
        joints = walk.joints(walk.propagate(np.repeat(x0[None], P, 0), 3.0, rng))
        frame = (template, feats.distance, image.edge_grid, 25.0,
                 config.chamfer.edge_max_distance_px)
        cpu_s, cpu = _best_time(lambda joints=joints, frame=frame: chamfer_errors(
            project_parts(joints, radii, seq.cameras), *frame))
        gpu_rate = diff = None
        if gpu:
            gpu_s, values = _best_time(lambda joints=joints, frame=frame: chamfer_errors_cuda(
                joints, radii, seq.cameras, *frame))
            gpu_rate, diff = cpu.size / gpu_s, float(np.abs(values - cpu).max())
        rows.append((P, cpu.size / cpu_s, gpu_rate, diff))
    return rows


def cpu_share_rows(seq: SequenceFolder, counts: tuple[int, ...]) -> list[tuple]:
    """(particles, s/frame with the likelihood, s/frame without it), medians of frames 2-."""
    rows = []
    for P in counts:
        seconds = []
        for weight in (1.0, 0.0):
            config = TrackConfig(method="apf", particles=P, layers=5,
                                 chamfer=ChamferConfig(weight=weight),
                                 silhouette=SilhouetteConfig(weight_px=30.0 * weight))
            result = track(seq, config, range(seq.n_frames))
            seconds.append(float(np.median(result.seconds_per_frame[1:])))
        rows.append((P, *seconds))
    return rows


def tracker_rows(seq: SequenceFolder, n_frames: int, counts: tuple[int, ...]) -> list[tuple]:
    """(method, particles, CPU s/frame, GPU s/frame) on the first ``n_frames`` frames."""
    runs = [("ee", 0)] + [("apf", P) for P in counts]
    rows = []
    for method, P in runs:
        seconds = []
        for backend in ("cpu", "cuda"):
            config = TrackConfig(method=method, particles=P, layers=5 if method == "apf" else 10,
                                 chamfer=ChamferConfig(backend=backend))
            result = track(seq, config, range(n_frames))
            seconds.append(float(np.median(result.seconds_per_frame[1:])))
        rows.append((method, TrackConfig(method=method, particles=P).n_particles, *seconds))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--out", help="keep the synthetic sequences here")
    parser.add_argument("--quick", action="store_true",
                        help="small sizes: checks that the script and the GPU path work")
    args = parser.parse_args()
    quick = args.quick
    frames = 3 if quick else args.frames
    size = (480, 270) if quick else (1920, 1080)
    small_frames = 4 if quick else 12
    problem = cuda_problem()
    print("GPU: usable" if problem is None else f"GPU: {problem}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        # the frame counts in the names: a folder of --out is reused only at its own size
        small = root / f"walk_640x480_{small_frames}"
        large = root / f"walk_{size[0]}x{size[1]}_{frames}"
        if not small.exists():
            synthesize(small, n_frames=small_frames, n_cameras=4, seed=7)
        print(f"\nEq. (4) with projection, 4 cameras at 640x480, {get_num_threads()} CPU "
              f"thread(s): camera-view evaluations/s")
        print(f"{'P':>6} {'CPU':>12} {'GPU':>12} {'GPU / CPU':>10} {'max |diff| px':>14}")
        for P, cpu, gpu, diff in kernel_rows(SequenceFolder.open(small), problem is None,
                                             KERNEL_PARTICLES[quick]):
            if gpu is None:
                print(f"{P:>6} {cpu:>12,.0f} {'-':>12} {'-':>10} {'-':>14}")
            else:
                print(f"{P:>6} {cpu:>12,.0f} {gpu:>12,.0f} {gpu / cpu:>10.1f} {diff:>14.2e}")
        print(f"\nWhat stays on the CPU: apf, 5 layers, 4 cameras at 640x480, "
              f"{get_num_threads()} thread(s): s/frame (median of the tracked frames from 2)")
        print(f"{'particles':>9} {'likelihood on':>14} {'likelihood off':>15}")
        for P, on, off in cpu_share_rows(SequenceFolder.open(small), SHARE_PARTICLES[quick]):
            print(f"{P:>9} {on:>14.3f} {off:>15.3f}")
        if problem is not None:
            print(f"\nNo GPU: the GPU columns and the tracker at {size[0]}x{size[1]} are left "
                  f"out.")
            return
        if not large.exists():
            synthesize(large, n_frames=frames, n_cameras=4, seed=7, size=size)
        print(f"\nTracker, 4 cameras at {size[0]}x{size[1]}: s/frame (median of tracked frames "
              f"2-{frames - 1})")
        print(f"{'method':>6} {'particles':>9} {'CPU':>8} {'GPU':>8} {'GPU fps':>8}")
        for method, P, cpu, gpu in tracker_rows(SequenceFolder.open(large), frames,
                                                TRACKER_PARTICLES[quick]):
            print(f"{method:>6} {P:>9} {cpu:>8.3f} {gpu:>8.3f} {1 / gpu:>8.1f}")


if __name__ == "__main__":
    main()
