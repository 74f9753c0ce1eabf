"""The ``eetrack`` command: a thin layer over the library.

Every error is one line ``eetrack <command>: error: <file or option>: <problem>`` and exit status
2; ``eetrack --debug <command> ...`` shows the traceback instead. Ctrl-C exits with status 130.

The commands and their options: ``eetrack --help``, ``eetrack <command> --help`` and
docs/commands.md.
"""

from __future__ import annotations

import argparse
from importlib import metadata

from eetrack.cli.arguments import Parser, count, fraction, positive, seed, threads, track_length
from eetrack.cli.commands import (
    cmd_batch,
    cmd_calibrate_board,
    cmd_calibrate_keypoints,
    cmd_demo,
    cmd_detect,
    cmd_evaluate,
    cmd_export,
    cmd_humaneva_benchmark,
    cmd_humaneva_convert,
    cmd_import_pose2sim,
    cmd_sync,
    cmd_synth,
    cmd_track,
    cmd_train_appearance,
    cmd_train_prior,
    cmd_view,
)
from eetrack.inference.methods import METHODS

__all__ = ["build_parser"]


def _add_tracking_options(p: argparse.ArgumentParser) -> None:
    """The tracking options that ``track`` and ``batch`` share (:func:`commands._track_config`)."""
    p.add_argument("--method", choices=METHODS,
                   help="pf: SIR; apf: annealed particle filter (default); ee: the paper's "
                        "end-effector method")
    p.add_argument("--particles", type=count,
                   help="pose particles (per layer for apf and ee; default: apf 600 with "
                        "keypoints, else 800; ee 560; pf 8000)")
    p.add_argument("--layers", type=count, help="annealing layers (apf, ee; default 10)")
    p.add_argument("--prior", help="motion prior .npz from train-prior, or none (random walk, "
                                   "the default)")
    p.add_argument("--appearance",
                   help="ee's limb eigen-templates: an .npz from train-appearance, initial "
                        "(learned from the first frame, default) or none (edges only)")
    p.add_argument("--init", choices=["groundtruth", "auto"],
                   help="start from the first frame's ground truth, or automatically from the "
                        "2D keypoints (default: ground truth when the sequence has it)")
    p.add_argument("--frames", help="frames A:B to track, B excluded (first = initialisation; "
                                    "default all)")
    p.add_argument("--seed", type=seed, help="seed of the tracker's random numbers (default 0)")
    p.add_argument("--no-figures", action="store_true", help="skip plots and overlays")


def _add_trial_arguments(p: argparse.ArgumentParser) -> None:
    """The HumanEva-I trial of ``humaneva convert`` and ``humaneva benchmark``."""
    p.add_argument("root", help="the HumanEva folder holding S1, S2, ...")
    p.add_argument("--subject", default="S1")
    p.add_argument("--action", default="Walking")
    p.add_argument("--trial", type=count, default=1)
    p.add_argument("--cameras", default="C1,C2,C3")


def _add_view_command(sub) -> None:
    """``eetrack view``: the 3D viewer page of an output folder."""
    p = sub.add_parser("view", help="a 3D viewer of an output folder: one self-contained HTML "
                                    "page (skeleton, cones, cameras, ground truth, errors)")
    p.add_argument("output", help="the output folder of eetrack track")
    p.add_argument("--sequence", help="the sequence folder: also inline every camera's image of "
                                      "every frame with the projected model (default: only "
                                      "report.json's sequence's cameras and ground truth)")
    p.add_argument("--out", help="HTML file to write (default: view.html in the output folder)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out outside the output folder")
    p.add_argument("--screenshot", help="also write a PNG screenshot of the page (needs "
                                        "chromium)")
    p.add_argument("--frame", type=int, default=0,
                   help="the row of the output shown in the screenshot (default 0)")
    p.add_argument("--size", default="1280x720", help="the screenshot's size WxH (default "
                                                      "1280x720)")
    p.set_defaults(func=cmd_view)


def _add_sync_command(sub) -> None:
    """``eetrack sync``: the cameras' time offsets from the keypoints."""
    p = sub.add_parser("sync", help="time offsets of unsynchronised cameras (sub-frame, the "
                                    "first camera the reference) from the keypoints' motion")
    p.add_argument("sequence", help="the sequence folder (its calibration is used)")
    p.add_argument("--out", required=True, help="offsets file to write (offsets.toml)")
    p.add_argument("--keypoints",
                   help="2D keypoints: a keypoints2d.npz or an OpenPose/Pose2Sim JSON folder "
                        "(default: the sequence's keypoints2d.npz, else detected)")
    p.add_argument("--max-offset", type=count,
                   help="largest offset searched between two cameras, frames (default: 2 s, "
                        "at most a third of the frames)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.set_defaults(func=cmd_sync)


def _add_calibrate_command(sub) -> None:
    """``eetrack calibrate board`` and ``eetrack calibrate keypoints``."""
    calibrate = sub.add_parser("calibrate", help="make a calibration.toml"
                               ).add_subparsers(dest="calibrate_command", required=True)
    p = calibrate.add_parser(
        "board", help="cameras from a ChArUco board or checkerboard in their synchronised frames",
        description="Per camera its intrinsics (pinhole, k1, k2, p1, p2) from its views of the "
                    "board, then every camera's pose from the frames where several see the "
                    "board at once, refined together. The world is the board's pose in the "
                    "first frame the first camera shares with another (docs/calibration.md).")
    p.add_argument("inputs", nargs="+", metavar="VIDEO_OR_IMAGE_DIR",
                   help="one video or image folder per camera, the first camera first; a camera "
                        "is named after its folder or the video's stem")
    p.add_argument("--board", required=True,
                   help="charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT (e.g. charuco:7x5:0.04:0.03:"
                        "5X5_100) or checkerboard:COLSxROWS:SQUARE_M; COLSxROWS count squares")
    p.add_argument("--out", required=True, help="the calibration file to write (.toml)")
    p.add_argument("--format", metavar="eetrack|pose2sim",
                   help="eetrack's calibration.toml or Pose2Sim's TOML (default: pose2sim for "
                        "Calib_*.toml, else eetrack)")
    p.add_argument("--report", help="also write a text reprojection report here")
    p.add_argument("--floor", action="store_true",
                   help="the board lies on the floor in the reference frame: its plane is z = 0, "
                        "Z up")
    p.add_argument("--frame-step", type=count, default=1,
                   help="look at every N-th frame only (videos)")
    p.add_argument("--overwrite", action="store_true", help="replace existing --out / --report")
    p.set_defaults(func=cmd_calibrate_board)
    p = calibrate.add_parser("keypoints", help="the cameras' extrinsics from the person's 2D "
                                               "keypoints alone (a few seconds of walking)")
    p.add_argument("sequence", help="the sequence folder (frames, optional keypoints)")
    p.add_argument("--out", required=True, help="calibration to write (e.g. SEQ/calibration.toml)")
    p.add_argument("--intrinsics", help="a calibration file whose intrinsics are used (default: "
                                        "the sequence's calibration.toml)")
    p.add_argument("--stature", type=positive,
                   help="the subject's height, metres: the scale (default sequence.toml's)")
    p.add_argument("--keypoints", help="2D keypoints: a keypoints2d.npz or an OpenPose/Pose2Sim "
                                       "JSON folder (default: the sequence's, else detected)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.set_defaults(func=cmd_calibrate_keypoints)


def _add_demo_and_synth_commands(sub) -> None:
    """``eetrack demo`` and ``eetrack synth``: synthetic walks."""
    p = sub.add_parser("demo", help="synthesise a walk, track it, evaluate and plot")
    p.add_argument("--out", default="demo_output", help="output folder (default demo_output)")
    p.add_argument("--frames", type=track_length, default=100,
                   help="frames of the rendered walk (default 100)")
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of the walk, its rendering and the trackers (default 0)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier demo folder")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("synth", help="render a synthetic walking sequence folder")
    p.add_argument("--out", required=True)
    p.add_argument("--frames", type=count,
                   help="frames (default 100; with --motion all that stay in view)")
    p.add_argument("--cameras", type=count, default=3, help="cameras (default 3)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the scene (default 0)")
    p.add_argument("--fps", type=positive, default=60.0, help="frame rate (default 60)")
    p.add_argument("--size", default="640x480", help="image size WxH (default 640x480)")
    p.add_argument("--distortion", action="store_true", help="HumanEva-like lens distortion")
    p.add_argument("--motion", help="drive the subject with a BVH mocap file")
    p.add_argument("--joint-map", help="TOML joint map for BVH skeletons with unknown names")
    p.add_argument("--style", default="walk",  # checked by cmd_synth: no cv2 import here
                   help="procedural gait style: walk (default), stooped (slow, bent at the "
                        "hips), brisk (fast long strides) or run (a jog); not with --motion")
    p.set_defaults(func=cmd_synth)


def _add_training_commands(sub) -> None:
    """``eetrack train-prior`` and ``eetrack train-appearance``."""
    p = sub.add_parser("train-prior", help="learn the PCA motion prior (eqs. 6-8) from mocap")
    p.add_argument("mocap", nargs="+", help="BVH files")
    p.add_argument("--out", required=True, help="prior file to write (.npz)")
    p.add_argument("--components", type=count, default=6, help="PCA components K (default 6)")
    p.add_argument("--fps", type=positive,
                   help="frame rate of the prior (default: the mocap's)")
    p.add_argument("--body", help="retarget to this subject: a sequence folder or body TOML")
    p.add_argument("--joint-map", help="TOML joint map for BVH skeletons with unknown names")
    p.set_defaults(func=cmd_train_prior)

    p = sub.add_parser("train-appearance",
                       help="learn the limb eigen-templates from sequences with ground truth")
    p.add_argument("sequences", nargs="+", help="sequence folders with groundtruth.npz")
    p.add_argument("--out", required=True, help="appearance model to write (.npz)")
    p.add_argument("--frames", help="candidate frames A:B (default: all valid)")
    p.add_argument("--patches", type=count, default=40,
                   help="patches per limb type (default 40)")
    p.add_argument("--components", type=count, default=15,
                   help="eigen-templates per limb (default 15)")
    p.set_defaults(func=cmd_train_appearance)


def _add_tracking_commands(sub) -> None:
    """``eetrack track``, ``eetrack detect`` and ``eetrack evaluate``."""
    p = sub.add_parser("track", help="track a sequence folder")
    p.add_argument("sequence")
    p.add_argument("--out", required=True)
    _add_tracking_options(p)
    p.add_argument("--keypoints",
                   help="2D keypoints: a keypoints2d.npz or an OpenPose/Pose2Sim JSON folder "
                        "(default: the sequence's keypoints2d.npz, else detected)")
    p.add_argument("--config", help="TOML configuration file (see docs/formats.md)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier eetrack output folder (never a folder of other "
                        "files; default: refuse a used one)")
    p.add_argument("--resume", action="store_true",
                   help="go on from the checkpoint of an interrupted run (saved every 25 frames)")
    p.add_argument("--offsets", help="the cameras' time offsets (an offsets.toml of eetrack "
                                     "sync): camera c's image of frame t is its own frame "
                                     "t - o_c; --frames count the first camera's frames")
    p.add_argument("--threads", type=threads,
                   help="CPU threads (cores) to use (default: all, or NUMBA_NUM_THREADS); the "
                        "results do not depend on it")
    p.add_argument("--people", choices=["one", "all"], default="one",
                   help="one: the most prominent person (default); all: every person found in "
                        "three views, followed while two see them, each with its identity "
                        "(docs/multi-person.md)")
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("detect", help="2D keypoints of every frame (MediaPipe BlazePose)")
    p.add_argument("sequence")
    p.add_argument("--detector", default="mediapipe",
                   help="the 2D detector: mediapipe (default, the only one so far)")
    p.add_argument("--out", help="keypoint file to write (default: SEQ/keypoints2d.npz)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing keypoints (an import's OpenPose JSON, say) and masks")
    p.add_argument("--scale", type=float, default=1.0,
                   help="downscale the images by S in (0, 1] before detection (default 1)")
    p.set_defaults(func=cmd_detect)

    p = sub.add_parser("evaluate", help="HumanEva errors of an output folder")
    p.add_argument("output")
    p.add_argument("sequence")
    p.set_defaults(func=cmd_evaluate)


def _add_export_command(sub) -> None:
    """``eetrack export``: an output folder as TRC, C3D, BVH, CSV or video."""
    p = sub.add_parser("export", help="write an output folder as TRC, C3D, BVH, CSV or an overlay "
                                      "video")
    p.add_argument("output", help="the output folder of eetrack track")
    p.add_argument("--format", required=True, choices=("trc", "c3d", "bvh", "csv", "video"))
    p.add_argument("--out", help="file to write (default: joints.<format>, or overlay.mp4, in "
                                 "the output folder)")
    p.add_argument("--sequence", help="the sequence folder: its fps and, for video, its images "
                                      "(default: report.json's)")
    p.add_argument("--fps", type=float,
                   help="frame rate (default: the sequence's, or 60 if it is not reachable)")
    p.add_argument("--no-groundtruth", action="store_true",
                   help="video: leave out the ground truth skeleton")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out file (outside the output folder)")
    p.set_defaults(func=cmd_export)


def _add_import_commands(sub) -> None:
    """``eetrack import pose2sim`` and ``eetrack humaneva convert|benchmark``."""
    importer = sub.add_parser("import", help="make a sequence folder from another tool's project"
                              ).add_subparsers(dest="import_command", required=True)
    p = importer.add_parser("pose2sim", help="a Pose2Sim trial folder (calibration, videos, "
                                             "pose JSON, pose-3d TRC)")
    p.add_argument("project", help="the trial folder")
    p.add_argument("--out", required=True, help="sequence folder to create")
    p.add_argument("--calibration", help="calibration file, if calibration/ holds several")
    p.add_argument("--reference-as-groundtruth", action="store_true",
                   help="write Pose2Sim's 3D result as groundtruth.npz (it is not mocap)")
    p.add_argument("--link", action="store_true", help="symlink the videos instead of copying")
    p.add_argument("--image-scale", type=fraction, default=1.0,
                   help="track at this fraction of the video resolution (e.g. 0.5)")
    p.add_argument("--stature", type=positive, help="the subject's height, metres")
    p.add_argument("--fps", type=positive, help="frame rate (default: the videos' own)")
    p.set_defaults(func=cmd_import_pose2sim)

    humaneva = sub.add_parser("humaneva", help="HumanEva-I: convert a trial to a sequence folder"
                              ).add_subparsers(dest="humaneva_command", required=True)
    p = humaneva.add_parser("convert", help="write a HumanEva-I trial as a sequence folder")
    _add_trial_arguments(p)
    p.add_argument("--frames", help="validate, train or A:B (synced frames, inclusive)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_humaneva_convert)
    p = humaneva.add_parser("benchmark", help="the paper's protocol: every method, equal budget")
    _add_trial_arguments(p)
    p.add_argument("--frames", default="validate", help="validate (default), train or A:B")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--particles-budget", type=count,
                   help="particles x layers of every method (default: each method's default)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_humaneva_benchmark)


def _add_batch_command(sub) -> None:
    """``eetrack batch``: many sequences and configurations on Dask."""
    p = sub.add_parser("batch", help="track many sequences and/or configurations on a Dask "
                                     "cluster (exit status 1 if a trial failed)",
                       description="Every sequence under every --configs file, each as "
                                   "`eetrack track` runs it (the options below override the "
                                   "files); exit status 1 if a trial failed.")
    p.add_argument("sequences", nargs="+", help="sequence folders")
    p.add_argument("--out", required=True,
                   help="folder of the output folders <sequence>[__<config>] and of batch.md "
                        "and batch.json; complete trials in it are skipped")
    cluster = p.add_mutually_exclusive_group()
    cluster.add_argument("--scheduler", help="address of a running Dask scheduler "
                                             "(default: a local cluster)")
    cluster.add_argument("--workers", type=count,
                         help="processes of the local cluster (default: one per core)")
    p.add_argument("--configs", nargs="+",
                   help="TOML configuration files; every sequence runs under each")
    p.add_argument("--offsets", metavar="NAME",
                   help="every sequence's own time offsets file, by its name inside the sequence "
                        "folder (offsets.toml from `eetrack sync SEQ --out SEQ/offsets.toml`)")
    _add_tracking_options(p)
    p.set_defaults(func=cmd_batch)


def build_parser() -> argparse.ArgumentParser:
    """The ``eetrack`` command's parser: every command, its options and its ``func``."""
    parser = Parser(prog="eetrack", description=__doc__.replace("``", "`"),
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error instead of one line")
    parser.add_argument("--version", action="version",
                        version=f"eetrack {metadata.version('eetrack')}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_demo_and_synth_commands(sub)
    _add_training_commands(sub)
    _add_tracking_commands(sub)
    _add_sync_command(sub)
    _add_export_command(sub)
    _add_view_command(sub)
    _add_import_commands(sub)
    _add_calibrate_command(sub)
    _add_batch_command(sub)
    return parser
