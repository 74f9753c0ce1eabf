"""The real-video example: Pose2Sim's balancing trial tracked with no ground truth.

Assembles a Pose2Sim project folder from ``../shared/data/pose2sim-balancing`` (symlinks:
calibration/Calib.qca.txt, videos/, pose-3d/ = Pose2Sim's own 3D result, and with ``--source
json`` pose/ = the OpenPose BODY_25B JSON), imports it with ``eetrack import pose2sim`` at half
resolution, tracks it with :func:`eetrack.pipeline.run_sequence` as ``eetrack track`` does
(``--init auto``: no ground truth anywhere, the run starts from the triangulated keypoints; with
``--source video`` the keypoints and person masks come from the default detector, BlazePose, run
by the tracking run itself) and scores the result against Pose2Sim's filtered 3D result (a
markerless reference with 1-3 cm noise of its own, not motion capture). With ``--ablation`` it
repeats the run with each cue switched off in turn (edges, silhouette, keypoints) and with each
foreground (none, the median background, the detector's person masks).

    python experiments/pose2sim_balancing.py [--out runs/pose2sim] [--source json|video]
        [--method apf] [--frames 100] [--ablation] [--data ../shared/data/pose2sim-balancing]

Prints a table (mean and worst-frame joint error, per joint), writes eetrack's output (joints,
report) into OUT/<source>/<variant>/ (OUT/<source>/<method>_<variant>/ for a method other than
apf) and the scores and the per-joint and error-over-time figures beside it, into
OUT/<source>/<variant>_scores/. It draws no overlays; ``eetrack export OUT/<source>/
<variant> --format video --sequence OUT/<source>/sequence`` renders them.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from eetrack.config.configfile import load_config
from eetrack.datasets.pose2sim import import_pose2sim, joints_from_trc
from eetrack.geometry.body import JOINT_NAMES
from eetrack.inference.tracker import TrackConfig
from eetrack.io.sequence import GroundTruth, SequenceFolder
from eetrack.pipeline.run import run_sequence
from eetrack.reporting import plots
from eetrack.reporting.outputs import evaluate_result, load_joints

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "pose2sim-balancing"
STATURE_M = 1.72  # PROVENANCE.md: the participant's height
VARIANTS = {
    "all cues": {},
    "no edges (eq. 4 off)": {"chamfer": {"weight": 0.0}},
    "the paper's cues (no keypoint term, no recovery)": {"keypoints": {"weight": 0.0},
                                                         "recovery": {"enabled": False}},
    "foreground none": {"features": {"foreground": "none"}},
    "foreground median": {"features": {"foreground": "median"}},
    "foreground mask (the detector's)": {"features": {"foreground": "mask"}},
}


def assemble_project(data: Path, project: Path, with_json: bool = True) -> Path:
    """A Pose2Sim trial folder of symlinks to the shared data (without pose/ if not with_json)."""
    if project.exists():
        shutil.rmtree(project)
    for sub in ("calibration", "videos", "pose", "pose-3d"):
        (project / sub).mkdir(parents=True)
    if not with_json:
        (project / "pose").rmdir()
    (project / "calibration" / "Calib.qca.txt").symlink_to(
        data / "calibration" / "Calib.qca.txt")
    for video in sorted((data / "videos").glob("*.mp4")):
        (project / "videos" / video.name).symlink_to(video)
    for folder in sorted((data / "reference" / "openpose-2d").iterdir()) if with_json else ():
        (project / "pose" / folder.name).symlink_to(folder)
    for trc in sorted((data / "reference").glob("*.trc")):
        (project / "pose-3d" / trc.name).symlink_to(trc)
    return project


def import_trial(data: Path, out: Path, with_json: bool = True) -> tuple[Path, Path]:
    """The trial's project (:func:`assemble_project`) and its sequence, imported afresh.

    ``out/project`` and ``out/sequence``: at half resolution with the participant's stature, the
    videos linked. Returns (project, sequence).
    """
    project = assemble_project(data.resolve(), out / "project", with_json)
    sequence = out / "sequence"
    if sequence.exists():
        shutil.rmtree(sequence)
    import_pose2sim(project, sequence, link=True, image_scale=0.5, stature_m=STATURE_M)
    return project, sequence


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/pose2sim")
    parser.add_argument("--data", type=Path, default=DATA,
                        help="the pose2sim-balancing data folder (default ../shared/data/...)")
    parser.add_argument("--source", choices=("json", "video"), default="json",
                        help="keypoints: the trial's OpenPose JSON, or detected from the videos")
    parser.add_argument("--method", default="apf")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ablation", action="store_true")
    args = parser.parse_args()
    out = Path(args.out) / args.source
    if not (args.data / "videos").is_dir():
        parser.error(f"--data {args.data}: no videos/ folder (the pose2sim-balancing data)")
    project, seq_path = import_trial(args.data, out, args.source == "json")
    reference, _ = joints_from_trc(next((project / "pose-3d").glob("*filt*.trc")))
    truth = GroundTruth(reference, np.isfinite(reference).all(axis=(1, 2)))
    with SequenceFolder.open(seq_path) as seq:
        assert seq.groundtruth is None  # the run sees no ground truth
    variants = VARIANTS if args.ablation else {"all cues": {}}
    rows = {}
    for name, overrides in variants.items():
        config = load_config(TrackConfig, None, {"method": args.method, "seed": args.seed,
                                                 "init": "auto", **overrides})
        variant = name.split(" (")[0].replace(" ", "_").replace(",", "")
        folder = out / (variant if args.method == "apf" else f"{args.method}_{variant}")
        try:
            report = run_sequence(seq_path, config, folder, overwrite=True, figures=False,
                                  frames=lambda n: range(min(n, args.frames)))
        except ValueError as err:  # e.g. the mask foreground of a sequence without masks
            print(f"{name}: {err}")
            continue
        joints, frames = load_joints(folder)
        scores = evaluate_result(joints, frames, truth)
        # beside eetrack's output folder, which holds only what eetrack wrote (a later run
        # with --overwrite refuses a folder with files of others)
        scored = folder.with_name(f"{folder.name}_scores")
        scored.mkdir(exist_ok=True)
        (scored / "reference_errors.json").write_text(json.dumps(scores, indent=2))
        plots.per_joint_error_bars({name: scores["per_joint_error_mm"]},
                                   scored / "per_joint_error.png",
                                   title="Joint error against Pose2Sim's 3D result")
        per_frame = np.array([np.nan if v is None else v for v in scores["per_frame_error_mm"]])
        plots.error_over_time(frames[1:], {name: per_frame}, scored / "error_over_time.png",
                              threshold_mm=150.0)
        rows[name] = (scores, report)
    print(f"\n{args.method}, {args.frames} frames, 4 cameras at half resolution, --init auto, "
          f"keypoints from {'the JSON' if args.source == 'json' else 'BlazePose'}")
    print("| variant | mean (mm) | worst frame (mm) | frames lost | foreground | s/frame |")
    print("|---|---|---|---|---|---|")
    for name, (scores, report) in rows.items():
        print(f"| {name} | {scores['mean_error_mm']:.1f} | {scores['max_frame_error_mm']:.1f} |"
              f" {len(report['lost_frames'])} | {report.get('foreground')} |"
              f" {report['seconds_per_frame']:.2f} |")
    scores = rows["all cues"][0]
    print("\nper joint (mm): " + ", ".join(f"{j} {scores['per_joint_error_mm'][j]:.0f}"
                                           for j in JOINT_NAMES))


if __name__ == "__main__":
    main()
