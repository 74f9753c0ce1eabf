"""Calibration from the person's keypoints: `eetrack calibrate keypoints` on renders and real video.

Renders. Per seed a procedural walk (``--frames``, default 480: 8 s at 60 fps, about half a
circle around the cameras' centre) is rendered into 4 cameras
(640x480, :func:`eetrack.synthetic.sequences.default_cameras`); the extrinsics are calibrated
from the default detector's keypoints (BlazePose) with the true intrinsics and the subject's
stature, and compared with the true cameras after a similarity alignment of the camera centres
(:func:`eetrack.geometry.alignment.camera_errors`): centre errors, rotation errors. Both
calibrations are then tracked as `eetrack track` does (default configuration, started from the
ground truth, the estimated one in its own world with the ground truth carried into it by the
same similarity) and scored.

Real trial. Pose2Sim's balancing trial, its OpenPose JSON and its Qualisys intrinsics: the camera
centres and rotations against its Qualisys calibration after the same alignment.

    python experiments/calibrate_keypoints.py [--out runs/calibrate] [--seeds 0 1]
        [--frames 480] [--track-frames 100] [--skip-renders] [--skip-real]
        [--data ../shared/data/...] [--sequences SEQ ...]

``--sequences`` calibrates given rendered sequence folders (with their ground truth and saved
keypoints, such as the in-step renders of ``experiments/sync_offsets.py``) instead of new
renders, without tracking: one row per folder.

Prints one markdown table per part and writes everything under OUT.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np

from eetrack.config.configfile import load_config
from eetrack.geometry.alignment import camera_errors, similarity_transform
from eetrack.geometry.cameras import Camera
from eetrack.inference.tracker import TrackConfig
from eetrack.io.calibration import read_calibration, write_calibration_toml
from eetrack.io.sequence import GroundTruth, SequenceFolder
from eetrack.pipeline.keypoint_calibration import calibrate_sequence
from eetrack.pipeline.run import run_sequence
from eetrack.synthetic.sequences import synthesize

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pose2sim_balancing import DATA, STATURE_M, import_trial


def compare(estimated: list[Camera], true: list[Camera]):
    """Centre errors (mm) and rotation errors (degrees) after the alignment, and the alignment."""
    found = camera_errors(estimated, true)
    alignment = similarity_transform(np.array([c.centre for c in estimated]),
                                     np.array([c.centre for c in true]))
    return found["centre_mm"], found["rotation_deg"], alignment


def _fmt(values) -> str:
    return ", ".join(f"{v:.1f}" for v in values)


def _track(seq: Path, out: Path, n_frames: int) -> float:
    config = load_config(TrackConfig, None, {"seed": 0})
    report = run_sequence(seq, config, out, frames=lambda n: range(min(n, n_frames)),
                          overwrite=True, figures=False, progress=False)
    return report["mean_error_mm"]


def _in_estimated_world(seq: Path, estimated: Path, folder: Path, alignment) -> Path:
    """The sequence with the estimated calibration and its ground truth carried into it."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    (folder / "images").symlink_to((seq / "images").resolve())
    shutil.copy(seq / "sequence.toml", folder / "sequence.toml")
    for name in ("keypoints2d.npz", "masks.npz"):  # the detector's, saved by the calibration
        if (seq / name).is_file():
            shutil.copy(seq / name, folder / name)
    write_calibration_toml(folder / "calibration.toml", read_calibration(estimated))
    s, R, t = alignment
    with SequenceFolder.open(seq) as truth:
        joints = ((truth.groundtruth.joints - t) @ R) / s  # X_est = R^T (X_true - t) / s
        GroundTruth(joints, truth.groundtruth.valid).save(folder / "groundtruth.npz")
    return folder


def renders(out: Path, seeds: list[int], n_frames: int, track_frames: int) -> None:
    print("| seed | centre error (mm) | rotation error (deg) | scale | RMS (px) |"
          " tracked, true calibration (mm) | tracked, from keypoints (mm) |")
    print("|---|---|---|---|---|---|---|")
    for seed in seeds:
        folder = out / f"seed{seed}"
        if folder.exists():
            shutil.rmtree(folder)
        seq = synthesize(folder / "sequence", n_frames=n_frames, n_cameras=4, seed=seed)
        with SequenceFolder.open(seq) as s:
            true, stature = s.cameras, s.body["stature_m"]
        result = calibrate_sequence(seq, folder / "estimated.toml", stature_m=stature,
                                    progress=False)
        centre, rotation, alignment = compare(result.cameras, true)
        moved = _in_estimated_world(seq, folder / "estimated.toml", folder / "estimated_seq",
                                    alignment)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            errors = [_track(p, folder / f"track_{name}", track_frames)
                      for name, p in (("true", seq), ("estimated", moved))]
        print(f"| {seed} | {_fmt(centre)} | {_fmt(rotation)} | {alignment[0]:.3f} | "
              f"{_fmt(result.rms_px.values())} | {errors[0]:.1f} | {errors[1]:.1f} |",
              flush=True)


def given(out: Path, sequences: list[Path]) -> None:
    """Calibrate rendered sequence folders as they are: one row per folder."""
    print("| sequence | centre error (mm) | rotation error (deg) | scale | RMS (px) |")
    print("|---|---|---|---|---|")
    for k, seq in enumerate(sequences):
        with SequenceFolder.open(seq) as s:
            true, stature = s.cameras, s.body["stature_m"]
        result = calibrate_sequence(seq, out / f"given{k}.toml", stature_m=stature,
                                    overwrite=True, progress=False)
        centre, rotation, alignment = compare(result.cameras, true)
        print(f"| {seq} | {_fmt(centre)} | {', '.join(f'{r:.2f}' for r in rotation)} | "
              f"{alignment[0]:.3f} | {_fmt(result.rms_px.values())} |", flush=True)


def real(out: Path, data: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the videos' 8 missing pixel columns
        _, seq = import_trial(data, out)
        result = calibrate_sequence(seq, out / "estimated.toml", stature_m=STATURE_M,
                                    overwrite=True, progress=False)
    true = read_calibration(seq / "calibration.toml")
    centre, rotation, alignment = compare(result.cameras, true)
    print("| camera | centre error (mm) | rotation error (deg) | RMS (px, 1088x1920) |")
    print("|---|---|---|---|")
    for cam, c, r in zip(true, centre, rotation, strict=True):
        print(f"| {cam.name} | {c:.1f} | {r:.2f} | {result.rms_px[cam.name]:.2f} |")
    print(f"scale of the alignment {alignment[0]:.4f} (1: the stature gave the metric scale)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/calibrate"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--frames", type=int, default=480)
    parser.add_argument("--track-frames", type=int, default=100)
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--skip-renders", action="store_true")
    parser.add_argument("--skip-real", action="store_true")
    parser.add_argument("--sequences", type=Path, nargs="+")
    args = parser.parse_args()
    if args.sequences:
        args.out.mkdir(parents=True, exist_ok=True)
        given(args.out, args.sequences)
        return
    if not args.skip_real:
        real(args.out / "real", args.data)
    if not args.skip_renders:
        renders(args.out / "renders", args.seeds, args.frames, args.track_frames)


if __name__ == "__main__":
    main()
