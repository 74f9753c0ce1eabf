"""Video to 3D joints end to end: eetrack against Pose2Sim, per stage, on 1 and 2 cores.

    python benchmarks/route_speed.py [--sequences procedural_4cams ...] [--frames 100]
        [--size 640x480] [--real] [--cores 1 2] [--out runs/route_speed]
        [--pose2sim-env runs/pose2sim_env]

What a user waits for, from a sequence folder of images or videos and a calibration to 3D joints:

- **eetrack**: ``eetrack detect SEQ`` (decoding and BlazePose, keypoints and person masks) then
  ``eetrack track SEQ --out OUT --init auto --no-figures`` with the defaults (start, tracking,
  offline refinement, the output files);
- **Pose2Sim**: the same detector output (the keypoints that ``eetrack detect`` wrote, as OpenPose
  JSON with a Calib.toml, :mod:`pose2sim_project`), then Pose2Sim 0.10.49's ``triangulation()``
  and ``filtering()`` in their own environment (created once, ``--pose2sim-env``).

Detection is the same command for both, and is counted in both totals. Every stage runs as its
own process pinned to the cores given (``taskset``; ``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS``
and ``OPENBLAS_NUM_THREADS`` set to their number) and is timed by wall clock, imports and
numba's compilation included except that numba's on-disk cache is warmed first by one untimed
``eetrack track`` of three frames. The ratio eetrack / Pose2Sim of the totals is measured in the
same run. Accuracy: the MPJPE over the 14 joints that both give (see
``benchmarks/compare_pose2sim.py``, whose renders and scores this reuses) against the ground
truth for renders; for the real trial (``--real``: the shared Pose2Sim balancing trial from its
four videos alone) against Pose2Sim's published result, which is not motion capture.

Writes ``OUT/route_speed.md`` and ``OUT/route_speed.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import compare_pose2sim as cmp
import pose2sim_project as p2s
from eetrack.io.keypoints import KEYPOINTS_FILE, load_keypoints
from eetrack.io.sequence import SequenceFolder

ROOT = Path(__file__).resolve().parents[1]
EETRACK = [str(Path(sys.executable).with_name("eetrack"))]
#: what a stage may leave in a sequence folder: removed before the detection is timed
DETECTED = (KEYPOINTS_FILE, "masks.npz")


def pinned(cores: int) -> tuple[list[str], dict]:
    """The command prefix and environment of a process on the first ``cores`` cores."""
    env = {**os.environ, "NUMBA_NUM_THREADS": str(cores), "OMP_NUM_THREADS": str(cores),
           "OPENBLAS_NUM_THREADS": str(cores), "MKL_NUM_THREADS": str(cores)}
    prefix = ["taskset", "-c", ",".join(str(c) for c in range(cores))]
    return (prefix if shutil.which("taskset") else []), env


def timed(command: list[str], cores: int, log: Path) -> float:
    """Wall-clock seconds of ``command`` pinned to ``cores`` cores; its output goes to ``log``."""
    prefix, env = pinned(cores)
    start = time.perf_counter()
    with log.open("w") as stream:
        done = subprocess.run(prefix + command, stdout=stream, stderr=subprocess.STDOUT,
                              env=env)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        tail = log.read_text(errors="replace").splitlines()[-5:]
        raise SystemExit(f"{' '.join(command)} failed (see {log}):\n" + "\n".join(tail))
    return seconds


def fresh_copy(source: Path, target: Path) -> Path:
    """The sequence folder without any detector output (images and videos linked, not copied)."""
    shutil.rmtree(target, ignore_errors=True)
    target.mkdir(parents=True)
    for item in source.iterdir():
        if item.name in DETECTED:
            continue
        link = target / item.name
        if item.is_dir():
            shutil.copytree(item, link,  # absolute links: OUT may be given relative
                            copy_function=lambda src, dst: os.symlink(os.path.abspath(src), dst))
        else:
            shutil.copy2(item, link)
    return target


def pose2sim_seconds(python: Path, seq_path: Path, project: Path, cores: int) -> tuple[float,
                                                                                        dict]:
    """Pose2Sim's triangulation and filtering of the keypoints in ``seq_path``, pinned."""
    with SequenceFolder.open(seq_path) as seq:
        cameras = [c.scaled(1.0 / seq.image_scale) for c in seq.cameras]
        fps, n_frames = seq.fps, seq.n_frames
    # keypoints2d.npz holds full-resolution pixels (docs/formats.md), as the calibration file
    keypoints = load_keypoints(seq_path / KEYPOINTS_FILE).most_confident_person()
    shutil.rmtree(project, ignore_errors=True)
    p2s.write_project(project, cameras, keypoints.xy, keypoints.confidence)
    distortion = any(np.any(c.dist != 0) for c in cameras)
    prefix, env = pinned(cores)
    start = time.perf_counter()
    info = p2s.run_pose2sim(python, project, fps, distortion, keypoints.layout,
                            prefix=prefix, env=env)
    seconds = time.perf_counter() - start
    _, filt = p2s.result_files(project)
    joints = p2s.trc_joints(filt, info["skeleton_ids"], fps, n_frames, keypoints.layout)
    return seconds, {"joints": joints, "steps": info["seconds"]}


def mpjpe(joints: np.ndarray, truth: np.ndarray) -> float:
    """Mean error (mm) over the 14 joints both systems give, frames where both are complete."""
    frames = np.arange(1, len(truth))
    both = np.intersect1d(cmp.complete(joints, frames), cmp.complete(truth, frames))
    return cmp.score(joints, truth, both).get("mpjpe_mm", float("nan"))


def route(name: str, source: Path, truth: np.ndarray, out: Path, python: Path,
          cores: int) -> dict:
    """Both routes on one sequence with ``cores`` cores: seconds per stage, errors."""
    work = out / f"{name}_{cores}core"
    seq_path = fresh_copy(source, work / "sequence")
    with SequenceFolder.open(seq_path) as seq:
        n_frames = seq.n_frames
    detect = timed([*EETRACK, "detect", str(seq_path)], cores, work / "detect.log")
    track = timed([*EETRACK, "track", str(seq_path), "--out", str(work / "eetrack"),
                   "--init", "auto", "--no-figures", "--overwrite"], cores, work / "track.log")
    with np.load(work / "eetrack" / "joints.npz") as data:
        eetrack_joints = np.full((n_frames, *data["joints"].shape[1:]), np.nan)
        eetrack_joints[data["frames"]] = data["joints"]
    p2s_seconds, p2s_run = pose2sim_seconds(python, seq_path, work / "pose2sim" / "trial", cores)
    ee_total, p2s_total = detect + track, detect + p2s_seconds
    return {"sequence": name, "cores": cores, "frames": n_frames, "detect_s": detect,
            "eetrack_track_s": track, "eetrack_total_s": ee_total, "pose2sim_s": p2s_seconds,
            "pose2sim_steps_s": p2s_run["steps"], "pose2sim_total_s": p2s_total,
            "ratio": ee_total / p2s_total,
            "eetrack_mpjpe_mm": mpjpe(eetrack_joints, truth),
            "pose2sim_mpjpe_mm": mpjpe(p2s_run["joints"], truth)}


def table(rows: list[dict]) -> list[str]:
    lines = ["| sequence | cores | frames | detect (s) | eetrack track (s) | eetrack total (s) | "
             "Pose2Sim tri+filt (s) | Pose2Sim total (s) | total eetrack / Pose2Sim | "
             "MPJPE eetrack / Pose2Sim (mm) |", "|" + "---|" * 10]
    for r in rows:
        lines.append(f"| {r['sequence']} | {r['cores']} | {r['frames']} | {r['detect_s']:.1f} | "
                     f"{r['eetrack_track_s']:.1f} | {r['eetrack_total_s']:.1f} | "
                     f"{r['pose2sim_s']:.1f} | {r['pose2sim_total_s']:.1f} | "
                     f"**{r['ratio']:.2f}** | {r['eetrack_mpjpe_mm']:.1f} / "
                     f"{r['pose2sim_mpjpe_mm']:.1f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", nargs="*", default=["procedural_4cams"],
                        choices=list(cmp.SEQUENCES))
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--size", default="640x480", help="image size WxH of the renders")
    parser.add_argument("--real", action="store_true",
                        help="also the shared Pose2Sim trial from its four videos")
    parser.add_argument("--cores", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "route_speed")
    parser.add_argument("--pose2sim-env", type=Path, default=ROOT / "runs" / "pose2sim_env")
    parser.add_argument("--data", type=Path, default=cmp.DATA)
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    python = p2s.ensure_pose2sim(args.pose2sim_env)
    sources = []
    for name in args.sequences:
        folder = cmp.render(args.out / "sources" / f"{name}_{args.frames}f_{width}x{height}",
                            name, args.frames, (width, height))
        with SequenceFolder.open(folder) as seq:
            sources.append((name, folder, seq.groundtruth.joints))
    if args.real:
        sources.append(real_source(args.data, args.out / "sources" / "balancing", args.frames))
    warm = sources[0][1]
    timed([*EETRACK, "track", str(warm), "--out", str(args.out / "warm"), "--init", "auto",
           "--no-figures", "--overwrite", "--frames", "0:3"], 1, args.out / "warm.log")
    rows = []
    for name, folder, truth in sources:
        for cores in args.cores:
            print(f"{name}, {cores} core(s) ...", flush=True)
            rows.append(route(name, folder, truth, args.out, python, cores))
            print("\n".join(table(rows[-1:])), flush=True)
    text = ["# Video to 3D joints: eetrack against Pose2Sim, end to end", "",
            "    " + " ".join(["python benchmarks/route_speed.py", *sys.argv[1:]]), "",
            *table(rows), ""]
    (args.out / "route_speed.md").write_text("\n".join(text))
    (args.out / "route_speed.json").write_text(json.dumps(rows, indent=1))
    print("\n".join(text))


def real_source(data: Path, folder: Path, frames: int) -> tuple[str, Path, np.ndarray]:
    """The shared trial as a sequence of its videos and calibration, and Pose2Sim's result."""
    from eetrack.datasets.pose2sim import import_pose2sim, joints_from_trc
    from pose2sim_balancing import assemble_project

    seq_path = folder / "sequence"
    if not (seq_path / "sequence.toml").is_file():
        project = assemble_project(data.resolve(), folder / "project", with_json=False)
        import_pose2sim(project, seq_path, link=True, image_scale=0.5, stature_m=1.72)
    reference, _ = joints_from_trc(next((data / "reference").glob("*filt*.trc")), "body_25b")
    return "pose2sim_balancing (real, videos)", seq_path, reference[:frames]


if __name__ == "__main__":
    main()
