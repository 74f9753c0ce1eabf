"""Time offsets of cameras out of step: `eetrack sync` on renders and on the real Pose2Sim trial.

Renders. Per seed a procedural walk is rendered twice into 4 cameras (640x480): in step, and with
cameras 2-4 started late or early by offsets drawn in quarter frames within +-6 frames (the walk
drawn at 4x the frame rate, :func:`eetrack.synthetic.sequences.shifted_walk`). Both get their
keypoints from the default detector (BlazePose, run by `eetrack sync`), the shifted one's
offsets are estimated, and both are tracked as `eetrack track` does (the shifted one with the
estimated offsets) over the same frames, scored against the ground truth.

Real trial. Pose2Sim's balancing trial (4 videos, OpenPose JSON, Qualisys calibration) is imported
at half resolution, synchronised as it is (its own offsets o), then cut so that camera c starts
a_c frames later (a new sequence folder of images and keypoints): its offsets must come out as
``o_c + a_c - a_1``. With ``--track-real`` both are tracked (``--init auto``) and scored against
Pose2Sim's 3D result.

    python experiments/sync_offsets.py [--out runs/sync] [--seeds 0 1 2] [--frames 80]
        [--reuse] [--no-track] [--skip-renders] [--skip-real] [--track-real] [--cuts 0 1 2]
        [--data ../shared/data/pose2sim-balancing]

``--reuse`` keeps the renders (and their keypoints) of an earlier run into the same OUT;
``--no-track`` only estimates the offsets; ``--cuts`` picks the real trial's cuts.

Prints one table per part (markdown) and writes everything under OUT.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np

from eetrack.calibration.offsets import read_offsets
from eetrack.config.configfile import load_config
from eetrack.datasets.pose2sim import joints_from_trc
from eetrack.inference.tracker import TrackConfig
from eetrack.io.keypoints import KEYPOINTS_FILE, Keypoints2D, save_keypoints
from eetrack.io.sequence import GroundTruth, SequenceFolder, write_sequence
from eetrack.pipeline.run import run_sequence
from eetrack.pipeline.sync import sync_sequence
from eetrack.reporting.outputs import evaluate_result, load_joints
from eetrack.synthetic.sequences import default_cameras, shifted_walk, synthesize_from_joints

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pose2sim_balancing import DATA, import_trial

MAX_OFFSET = 6.0
MARGIN = 7
CUTS = ([0, 3, 0, 5], [4, 0, 2, 0], [0, 0, 7, 1])


def _offsets(path: Path) -> np.ndarray:
    return np.array(list(read_offsets(path).values()))


def _tracked(seq: Path, out: Path, frames: range, offsets=None, init="default") -> dict:
    config = load_config(TrackConfig, None, {"seed": 0, "init": init})
    run_sequence(seq, config, out, frames=lambda n: frames, overwrite=True, figures=False,
                 progress=False, offsets=offsets)
    return load_joints(out)


def renders(out: Path, seeds: list[int], n_frames: int, reuse: bool, track: bool) -> None:
    """The render part: one row per seed."""
    cameras = default_cameras(4)
    print("| seed | true offsets (frames) | estimated | worst error | in step: estimated |"
          " tracked in step (mm) | out of step, estimated offsets (mm) | true offsets (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for seed in seeds:
        rng = np.random.default_rng(1000 + seed)
        truth = np.concatenate([[0.0], np.round(rng.uniform(-MAX_OFFSET, MAX_OFFSET, 3) * 4) / 4])
        folders = {}
        for name, offsets in (("in_step", np.zeros(4)), ("shifted", truth)):
            reference, seen, stature = shifted_walk(n_frames, offsets, seed=seed, margin=MARGIN)
            folder = out / f"seed{seed}" / name
            if not (reuse and (folder / KEYPOINTS_FILE).exists()):
                if folder.exists():
                    shutil.rmtree(folder)
                synthesize_from_joints(folder, reference, 60.0, cameras, seed=seed,
                                       stature_m=stature, camera_joints=seen)
            sync_sequence(folder, folder.parent / f"{name}_offsets.toml", overwrite=True,
                          progress=False)
            folders[name] = folder
        parent = folders["shifted"].parent
        estimate = _offsets(parent / "shifted_offsets.toml")
        in_step = _offsets(folders["in_step"].parent / "in_step_offsets.toml")
        with SequenceFolder.open(folders["shifted"], dict(zip(
                [c.name for c in cameras], estimate.tolist(), strict=True))) as seq:
            frames = seq.covered_frames
            truth_joints = seq.groundtruth
        runs = (("in_step", None, "in_step"), ("shifted", parent / "shifted_offsets.toml",
                                                "estimated"),
                ("shifted", _write_true(parent, cameras, truth), "true")) if track else ()
        errors = [np.nan] * 3
        for k, (name, offsets, label) in enumerate(runs):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                joints, tracked = _tracked(folders[name], parent / f"track_{label}", frames,
                                           offsets)
            errors[k] = evaluate_result(joints, tracked, truth_joints)["mean_error_mm"]
        print(f"| {seed} | {_fmt(truth)} | {_fmt(estimate)} | "
              f"{np.abs(estimate - truth).max():.2f} | {_fmt(in_step)} | {errors[0]:.1f} | "
              f"{errors[1]:.1f} | {errors[2]:.1f} |", flush=True)


def _write_true(folder: Path, cameras, truth) -> Path:
    """The true offsets as an offsets file (the tracking they allow at best)."""
    path = folder / "true_offsets.toml"
    path.write_text("[offsets]\n" + "".join(f"{c.name} = {o}\n"
                                            for c, o in zip(cameras, truth, strict=True)))
    return path


def _fmt(values) -> str:
    return ", ".join(f"{v:+.2f}" for v in values)


def _cut(seq_path: Path, out: Path, cut: list[int]) -> Path:
    """The sequence with camera c starting ``cut[c]`` frames later (images and keypoints)."""
    if out.exists():
        shutil.rmtree(out)
    with SequenceFolder.open(seq_path) as seq:
        n = seq.n_frames - max(cut)
        keypoints = seq.keypoints
        frames = ([seq.image(k + a, c) for c, a in enumerate(cut)] for k in range(n))
        write_sequence(out, seq.cameras, frames, fps=seq.fps, image_format="jpg")
        index = np.arange(n)
        xy = np.stack([keypoints.xy[index + a, c] for c, a in enumerate(cut)], axis=1)
        conf = np.stack([keypoints.confidence[index + a, c] for c, a in enumerate(cut)], axis=1)
    save_keypoints(out / KEYPOINTS_FILE, Keypoints2D(xy, conf, keypoints.layout, keypoints.names,
                                                     keypoints.camera_names, keypoints.detector))
    return out


def real(out: Path, data: Path, track: bool, cuts: list[int]) -> None:
    """The real-trial part: the trial as it is, then cut three ways."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the videos' 8 missing pixel columns
        project, seq_path = import_trial(data, out)
        own = sync_sequence(seq_path, out / "offsets.toml", overwrite=True, progress=False)
        print(f"the trial as it is: offsets {_fmt(own.offsets)} "
              f"(uncertainty {_fmt(own.uncertainty)})")
        reference, _ = joints_from_trc(next((project / "pose-3d").glob("*filt*.trc")))
        print("| cut (frames) | expected | estimated | worst error | uncertainty |"
              + (" tracked as it is (mm) | cut, estimated offsets (mm) |" if track else ""))
        print("|---|---|---|---|---|" + ("---|---|" if track else ""))
        for k in cuts:
            cut = CUTS[k]
            folder = _cut(seq_path, out / f"cut{k}", cut)
            result = sync_sequence(folder, out / f"cut{k}_offsets.toml", overwrite=True,
                                   progress=False)
            expected = own.offsets + np.array(cut) - cut[0]
            row = (f"| {cut} | {_fmt(expected)} | {_fmt(result.offsets)} | "
                   f"{np.abs(result.offsets - expected).max():.2f} | "
                   f"{_fmt(result.uncertainty)} |")
            if track:
                row += _real_tracking(seq_path, folder, out / f"cut{k}_offsets.toml", cut,
                                      reference)
            print(row, flush=True)


def _real_tracking(seq_path, folder, offsets, cut, reference) -> str:
    """Both runs over the same instants (the cut's frames t are the trial's t + cut[0])."""
    with SequenceFolder.open(folder, read_offsets(offsets)) as seq:
        frames = seq.covered_frames
    scores = []
    for path, span, shift, offs in ((seq_path, range(frames.start + cut[0], frames.stop
                                                     + cut[0]), 0, None),
                                    (folder, frames, cut[0], offsets)):
        joints, tracked = _tracked(path, path.parent / f"track_{path.name}", span, offs,
                                   init="auto")
        truth = reference[shift:shift + max(tracked) + 1]
        scores.append(evaluate_result(joints, tracked, GroundTruth(
            truth, np.isfinite(truth).all(axis=(1, 2))))["mean_error_mm"])
    return f" {scores[0]:.1f} | {scores[1]:.1f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/sync"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--reuse", action="store_true")
    parser.add_argument("--no-track", action="store_true")
    parser.add_argument("--frames", type=int, default=80)
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--skip-renders", action="store_true")
    parser.add_argument("--skip-real", action="store_true")
    parser.add_argument("--track-real", action="store_true")
    parser.add_argument("--cuts", type=int, nargs="+", default=list(range(len(CUTS))))
    args = parser.parse_args()
    if not args.skip_real:
        real(args.out / "real", args.data, args.track_real, args.cuts)
    if not args.skip_renders:
        renders(args.out / "renders", args.seeds, args.frames, args.reuse, not args.no_track)


if __name__ == "__main__":
    main()
