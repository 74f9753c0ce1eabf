"""Peak memory of video to 3D joints on a long 4-camera 1080p trial, as a user runs it.

    python benchmarks/memory_route.py [--frames 1000] [--work runs/memory_route]
        [--track-args "--particles 100 --layers 3"] [--data ../shared/data/pose2sim-balancing]

The trial: the shared Pose2Sim balancing trial's four videos (1080x1920 and 1088x1920, 100
frames at 60 fps) played forwards and backwards until ``--frames`` frames, written as four MP4
videos at full resolution beside the trial's calibration (``eetrack import pose2sim`` at scale
1, then the videos replaced by the long ones). Then, in one process started as a user would,
``eetrack track SEQ --out OUT --init auto`` with the figures: decoding, BlazePose detection (the
cameras in worker processes where the run has four cores or more), the start, tracking, the
offline refinement, the outputs and the overlays. The peak is the largest sum, over the process
and its children (the detection's workers, if any), of their resident memory (``VmRSS`` of
``/proc``, sampled every 0.2 s), and the largest single process's ``ru_maxrss``.

The memory of a run does not depend on its particle budget (800 x 36 doubles are 0.2 MB), so
``--track-args`` may set a small one to keep the benchmark short; the default budget's time per
frame is in ``docs/performance.md``. Linux only (``/proc``).
"""

from __future__ import annotations

import argparse
import json
import resource
import shlex
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2

from eetrack.io.frame_sources import uncalibrated_source

ROOT = Path(__file__).resolve().parents[1]
EETRACK = str(Path(sys.executable).with_name("eetrack"))


def _looped(source: Path, target: Path, n_frames: int) -> None:
    """``source`` played forwards and backwards until ``n_frames`` frames, as MP4 ``target``."""
    video = uncalibrated_source(source, source.stem)
    frames = list(video.iterate(0, video.n_frames))
    if len(frames) < 2:
        raise SystemExit(f"{source}: fewer than 2 frames could be read")
    cycle = frames + frames[-2:0:-1]
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(target), cv2.VideoWriter_fourcc(*"mp4v"), 60.0, (w, h))
    for t in range(n_frames):
        writer.write(cycle[t % len(cycle)])
    writer.release()


def build_trial(data: Path, work: Path, n_frames: int) -> Path:
    """The long trial's sequence folder (made once under ``work``)."""
    sequence = work / f"balancing_{n_frames}f"
    if (sequence / "videos").is_dir() and (sequence / "calibration.toml").is_file():
        return sequence
    shutil.rmtree(sequence, ignore_errors=True)
    subprocess.run([EETRACK, "import", "pose2sim", str(data), "--out", str(sequence),
                    "--calibration", str(data / "calibration" / "Calib.qca.txt"),
                    "--stature", "1.72"], check=True, stdout=subprocess.DEVNULL)
    for video in sorted((sequence / "videos").iterdir()):
        _looped(data / "videos" / video.name, video, n_frames)
    return sequence


def _tree_rss_mib(pid: int) -> float:
    """The resident memory of ``pid`` and all its descendants (MiB), from ``/proc``."""
    total, pending = 0, [pid]
    while pending:
        p = pending.pop()
        try:
            status = Path(f"/proc/{p}/status").read_text()
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        for line in status.splitlines():
            if line.startswith("VmRSS:"):
                total += int(line.split()[1])
        pending.extend(int(c) for c in children)
    return total / 1024


def measure(command: list[str]) -> dict:
    """Run ``command``; its wall time and peak memory (the sum over its process tree)."""
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    peak = [0.0]

    def sample():
        while process.poll() is None:
            peak[0] = max(peak[0], _tree_rss_mib(process.pid))
            time.sleep(0.2)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, stderr = process.communicate()
    sampler.join()
    if process.returncode != 0:
        raise SystemExit(f"{shlex.join(command)} failed:\n{stderr[-3000:]}")
    return {"seconds": time.perf_counter() - start, "peak_tree_rss_mib": peak[0],
            "largest_process_maxrss_mib":
                resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--work", type=Path, default=ROOT / "runs" / "memory_route")
    parser.add_argument("--track-args", default="--particles 100 --layers 3")
    parser.add_argument("--data", type=Path,
                        default=ROOT.parent / "shared" / "data" / "pose2sim-balancing")
    args = parser.parse_args()
    if not args.data.is_dir():
        raise SystemExit(f"{args.data}: the shared Pose2Sim trial is not there")
    args.work.mkdir(parents=True, exist_ok=True)
    sequence = build_trial(args.data, args.work, args.frames)
    out = args.work / "track"
    command = [EETRACK, "track", str(sequence), "--out", str(out), "--init", "auto",
               "--overwrite", *shlex.split(args.track_args)]
    for name in ("keypoints2d.npz", "masks.npz"):  # the run detects, as on a user's videos
        (sequence / name).unlink(missing_ok=True)
    row = measure(command) | {"frames": args.frames, "command": shlex.join(command)}
    report = json.loads((out / "report.json").read_text())
    row["frames_tracked"] = len(report["frames"])
    row["seconds_per_frame"] = report["seconds_per_frame"]
    (args.work / "memory_route.json").write_text(json.dumps(row, indent=1))
    print(f"| frames | wall (s) | peak RSS, process tree (MiB) | largest process (MiB) |\n"
          f"|---|---|---|---|\n| {args.frames} | {row['seconds']:.0f} | "
          f"{row['peak_tree_rss_mib']:.0f} | {row['largest_process_maxrss_mib']:.0f} |")
    print(f"command: {row['command']}")


if __name__ == "__main__":
    main()
