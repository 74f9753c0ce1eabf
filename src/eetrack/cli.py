"""The ``eetrack`` command: a thin layer over the library.

Every error is one line ``eetrack <command>: error: <file or option>: <problem>`` and exit status
2; ``eetrack --debug <command> ...`` shows the traceback instead. Ctrl-C exits with status 130.

The commands and their options: ``eetrack --help``, ``eetrack <command> --help`` and README
(Commands).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
import warnings
from pathlib import Path

from eetrack.inference.methods import METHODS

__all__ = ["main"]


class _UsageError(Exception):
    """A command line that the parser refused (reported by :func:`main`, exit status 2)."""

    def __init__(self, prog: str, message: str):
        super().__init__(message)
        self.prog = prog


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors reach :func:`main` instead of exiting with a usage text."""

    def error(self, message):
        """Raise the error for :func:`main` to report on one line."""
        raise _UsageError(self.prog, message)


def _number(text: str, kind, ok, wanted: str):
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value) or not ok(value):
        raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}")
    return value


def _count(text: str) -> int:
    """A whole number >= 1 (an argparse type)."""
    return _number(text, int, lambda v: v >= 1, "a whole number >= 1")


def _seed(text: str) -> int:
    """A whole number >= 0 (an argparse type)."""
    return _number(text, int, lambda v: v >= 0, "a whole number >= 0")


def _threads(text: str) -> int:
    """A thread count from 1 to the cores numba may use (an argparse type)."""
    from numba import config
    return _number(text, int, lambda v: 1 <= v <= config.NUMBA_NUM_THREADS,
                   f"a whole number from 1 to {config.NUMBA_NUM_THREADS} (the cores numba may "
                   "use here; NUMBA_NUM_THREADS sets that)")


def _positive(text: str) -> float:
    """A finite number > 0 (an argparse type)."""
    return _number(text, float, lambda v: v > 0, "a number > 0")


def _fraction(text: str) -> float:
    """A number in (0, 1] (an argparse type)."""
    return _number(text, float, lambda v: 0 < v <= 1, "a number in (0, 1]")


def _frame_range(text: str | None, n_frames: int) -> range:
    """Parse ``A:B`` (Python slice semantics, either end optional) into a range of frames."""
    if text is None:
        return range(n_frames)
    try:
        a, b = text.split(":")
        start = int(a) if a else 0
        stop = int(b) if b else n_frames
    except ValueError:
        raise ValueError(f"--frames must look like A:B (A: or :B also work), got {text!r}"
                         ) from None
    frames = range(n_frames)[start:stop]
    if len(frames) < 2:
        raise ValueError(f"--frames {text} selects {len(frames)} frame(s) of {n_frames}; "
                         "tracking needs at least 2")
    return frames


def _track_config(args):
    from eetrack.inference.tracker import TrackConfig
    from eetrack.io.configfile import load_config

    overrides = {k: v for k, v in (("method", args.method), ("particles", args.particles),
                                   ("layers", args.layers), ("seed", args.seed),
                                   ("init", args.init), ("prior", args.prior),
                                   ("appearance", args.appearance)) if v is not None}
    return load_config(TrackConfig, args.config, overrides)


def _print_report(report: dict, out: Path) -> None:
    line = (f"{report['method']}: {len(report['frames'])} frames, "
            f"{report['seconds_per_frame']:.3f} s/frame, "
            f"{report['likelihood_evaluations_per_frame']:.0f} likelihood evaluations/frame")
    if report.get("mean_error_mm") is not None:
        line += (f"\nmean joint error {report['mean_error_mm']:.1f} mm "
                 f"(worst frame {report['max_frame_error_mm']:.1f} mm)")
    print(line)
    print(f"results in {out}")


def cmd_synth(args) -> None:
    from eetrack.synthetic.sequences import synthesize, synthesize_from_mocap

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must look like 640x480, got {args.size!r}") from None
    if min(w, h) < 16:
        raise ValueError(f"--size must be at least 16x16 pixels, got {args.size!r}")
    common = dict(n_cameras=args.cameras, seed=args.seed, fps=args.fps,
                  distortion=args.distortion, size=(w, h), progress=True)
    if args.motion:
        path = synthesize_from_mocap(args.out, args.motion, n_frames=args.frames,
                                     joint_map=args.joint_map, **common)
    else:
        path = synthesize(args.out, n_frames=args.frames or 100, **common)
    print(f"wrote sequence {path}")


def cmd_train_prior(args) -> None:
    from eetrack.training.prior import train_prior

    _, report = train_prior(args.mocap, args.out, components=args.components, fps=args.fps,
                            body=args.body, joint_map=args.joint_map)
    print(report)


def _keypoints(path: str | None, seq):
    """2D keypoints given on the command line: a keypoints2d.npz or an OpenPose JSON folder."""
    from eetrack.io.keypoints import load_keypoints, read_openpose_folder

    if path is None:
        return None
    path = Path(path)
    keypoints = (read_openpose_folder(path, seq.camera_names) if path.is_dir()
                 else load_keypoints(path))
    return seq.at_image_scale(keypoints)


def _run_track(seq_path: Path, out: Path, config, frames_text, figures: bool,
               keypoints: str | None = None, resume: bool = False) -> dict:
    from eetrack.inference.checkpoint import checkpoint_beside
    from eetrack.inference.tracker import track
    from eetrack.io.configfile import to_dict
    from eetrack.io.sequence import SequenceFolder
    from eetrack.observation.detectors import detected_keypoints
    from eetrack.reporting.outputs import write_outputs

    with SequenceFolder.open(seq_path) as seq:
        frames = _frame_range(frames_text, seq.n_frames)
        given, gt = _keypoints(keypoints, seq), seq.groundtruth
        no_truth = gt is None or not gt.valid[frames[0]]
        if given is None and seq.keypoints is None and (
                config.init == "auto" or (config.init == "default" and no_truth)):
            given = detected_keypoints(seq)  # MediaPipe, if installed; else one line
        out.parent.mkdir(parents=True, exist_ok=True)
        saving = checkpoint_beside(out, to_dict(config), seq.path, frames, resume)
        result = track(seq, config, frames, progress=True, keypoints=given, checkpoint=saving)
        report = write_outputs(out, seq, config, result, figures=figures)
    saving.remove()
    return report


def cmd_track(args) -> None:
    from eetrack.reporting.outputs import check_output_folder

    if args.threads is not None:
        from numba import set_num_threads
        set_num_threads(args.threads)
    config = _track_config(args)
    check_output_folder(Path(args.out), args.overwrite)
    report = _run_track(Path(args.sequence), Path(args.out), config, args.frames,
                        not args.no_figures, args.keypoints, args.resume)
    _print_report(report, Path(args.out))


def cmd_import_pose2sim(args) -> None:
    from eetrack.io.pose2sim import import_pose2sim

    out = import_pose2sim(args.project, args.out, calibration=args.calibration,
                          as_groundtruth=args.reference_as_groundtruth, link=args.link,
                          image_scale=args.image_scale, stature_m=args.stature)
    print(f"sequence folder written to {out}")


def cmd_detect(args) -> None:
    from eetrack.io.keypoints import KEYPOINTS_FILE, save_keypoints
    from eetrack.io.sequence import SequenceFolder
    from eetrack.observation.detectors import DetectorUnavailable, detect_sequence

    out = Path(args.out) if args.out else Path(args.sequence) / KEYPOINTS_FILE
    with SequenceFolder.open(args.sequence) as seq:
        if not out.parent.is_dir():
            raise ValueError(f"--out {out}: no such folder {out.parent}")
        start = time.perf_counter()
        try:
            keypoints = detect_sequence(seq, args.detector, scale=args.scale, progress=True)
        except DetectorUnavailable as err:  # a missing optional package: exit 2, one line
            raise ValueError(str(err)) from None
        seconds = time.perf_counter() - start
    save_keypoints(out, keypoints)
    found = (keypoints.confidence > 0).any(axis=-1).mean()
    print(f"{keypoints.n_frames} frames x {keypoints.n_cameras} cameras: a person in "
          f"{found:.1%} of the images, {seconds / keypoints.n_frames:.3f} s/frame; "
          f"keypoints in {out}")


def cmd_evaluate(args) -> None:
    from eetrack.io.sequence import SequenceFolder
    from eetrack.reporting.outputs import evaluate_result, load_joints

    joints, frames = load_joints(Path(args.output))
    with SequenceFolder.open(args.sequence) as seq:
        if seq.groundtruth is None:
            raise ValueError(f"{args.sequence} has no groundtruth.npz to evaluate against")
        if frames.max() >= seq.n_frames:
            raise ValueError(f"{args.output} has frames up to {frames.max()} but "
                             f"{args.sequence} has {seq.n_frames}")
        summary = evaluate_result(joints, frames, seq.groundtruth)
    print(json.dumps({k: summary[k] for k in ("mean_error_mm", "max_frame_error_mm",
                                              "mean_error_relative_mm", "per_joint_error_mm")
                      if k in summary}, indent=2))


def cmd_export(args) -> None:
    if args.format == "video":
        from eetrack.reporting.video import export_video

        result = export_video(args.output, args.out, args.sequence, args.fps,
                              groundtruth=not args.no_groundtruth)
        print(f"wrote {result['path']}: {result['frames']} frames at {result['fps']:g} fps, "
              f"codec {result['codec']}")
        return
    from eetrack.io.exports import export

    result = export(args.output, args.format, args.out, args.sequence, args.fps)
    print(f"wrote {result['path']}: {result['frames']} frames at {result['fps']:g} fps "
          f"(from {result['fps_source']})")
    if "max_error_mm" in result:
        print(f"the BVH skeleton reproduces the tracked joints within "
              f"{result['max_error_mm']:.2g} mm")


def cmd_demo(args) -> None:
    from eetrack.inference.tracker import TrackConfig
    from eetrack.io.sequence import SequenceFolder, body_shape_for
    from eetrack.motion.prior import save_prior
    from eetrack.reporting.outputs import check_output_folder
    from eetrack.synthetic.sequences import synthesize
    from eetrack.training.prior import procedural_prior

    out = check_output_folder(Path(args.out), args.overwrite)
    shutil.rmtree(out, ignore_errors=True)  # with --overwrite nothing of an older demo remains
    start = time.perf_counter()
    print(f"synthesising a {args.frames}-frame walk seen by 3 cameras ...")
    seq_path = synthesize(out / "sequence", n_frames=args.frames, n_cameras=3, seed=args.seed,
                          progress=True)
    with SequenceFolder.open(seq_path) as seq:
        shape = body_shape_for(seq, seq.groundtruth.joints[0])
        fps = seq.fps
    print("training a motion prior on procedural gaits (other seeds than the rendered one) ...")
    prior_path = out / "procedural_prior.npz"
    save_prior(procedural_prior(shape, fps), prior_path)
    runs = (("track_apf", TrackConfig(method="apf", seed=args.seed)),
            ("track_ee_prior", TrackConfig(method="ee", seed=args.seed, prior=str(prior_path))))
    for name, config in runs:
        print(f"{name}: ", end="")
        report = _run_track(seq_path, out / name, config, None, True)
        _print_report(report, out / name)
    print(f"demo finished in {time.perf_counter() - start:.0f} s")


def cmd_train_appearance(args) -> None:
    from eetrack.training.appearance import save_eigen_figure, train_appearance

    frames = None
    if args.frames:
        a, _, b = args.frames.partition(":")
        try:
            frames = range(int(a or 0), int(b))
        except ValueError:
            raise ValueError(f"--frames must look like A:B, got {args.frames!r}") from None
    model, report = train_appearance(args.sequences, args.out, frames=frames,
                                     n_patches=args.patches, components=args.components)
    figure = save_eigen_figure(model, Path(args.out).with_suffix(".png"))
    print(report)
    print(f"eigen-templates (Fig. 3) in {figure}")


def cmd_humaneva_convert(args) -> None:
    from eetrack.io.humaneva.convert import convert

    path = convert(args.root, subject=args.subject, action=args.action, trial=args.trial,
                   cameras=_names(args.cameras), frames=args.frames, out=args.out)
    print(f"wrote sequence {path}")


def cmd_humaneva_benchmark(args) -> None:
    from eetrack.reporting.humaneva_benchmark import run_benchmark

    report = run_benchmark(args.root, subject=args.subject, action=args.action,
                           trial=args.trial, cameras=_names(args.cameras), frames=args.frames,
                           out=args.out, methods=_names(args.methods),
                           particles_budget=args.particles_budget, seed=args.seed,
                           progress=True)
    for note in report["notes"]:
        print(f"note: {note}")
    for method, result in report["methods"].items():
        print(f"{method}: official error {result['official_error_mm']:.1f} mm, "
              f"pelvis-relative {result['official_relative_error_mm']:.1f} mm")
    print(f"report in {Path(args.out) / 'benchmark.md'}")


def _names(text: str) -> list[str]:
    return [c.strip() for c in text.split(",") if c.strip()]


def _add_trial_arguments(p: argparse.ArgumentParser) -> None:
    """The HumanEva-I trial of ``humaneva convert`` and ``humaneva benchmark``."""
    p.add_argument("root", help="the HumanEva folder holding S1, S2, ...")
    p.add_argument("--subject", default="S1")
    p.add_argument("--action", default="Walking")
    p.add_argument("--trial", type=_count, default=1)
    p.add_argument("--cameras", default="C1,C2,C3")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="eetrack", description=__doc__,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error instead of one line")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="synthesise a walk, track it, evaluate and plot")
    p.add_argument("--out", default="demo_output", help="output folder (default demo_output)")
    p.add_argument("--frames", type=_count, default=100)
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--overwrite", action="store_true", help="replace an earlier demo folder")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("synth", help="render a synthetic walking sequence folder")
    p.add_argument("--out", required=True)
    p.add_argument("--frames", type=_count,
                   help="frames (default 100; with --motion all that stay in view)")
    p.add_argument("--cameras", type=_count, default=3)
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--fps", type=_positive, default=60.0)
    p.add_argument("--size", default="640x480", help="image size WxH (default 640x480)")
    p.add_argument("--distortion", action="store_true", help="HumanEva-like lens distortion")
    p.add_argument("--motion", help="drive the subject with a BVH mocap file")
    p.add_argument("--joint-map", help="TOML joint map for BVH skeletons with unknown names")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("train-prior", help="learn the PCA motion prior (eqs. 6-8) from mocap")
    p.add_argument("mocap", nargs="+", help="BVH files")
    p.add_argument("--out", required=True, help="prior file to write (.npz)")
    p.add_argument("--components", type=_count, default=6, help="PCA components K (default 6)")
    p.add_argument("--fps", type=_positive,
                   help="frame rate of the prior (default: the mocap's)")
    p.add_argument("--body", help="retarget to this subject: a sequence folder or body TOML")
    p.add_argument("--joint-map", help="TOML joint map for BVH skeletons with unknown names")
    p.set_defaults(func=cmd_train_prior)

    p = sub.add_parser("train-appearance",
                       help="learn the limb eigen-templates from sequences with ground truth")
    p.add_argument("sequences", nargs="+", help="sequence folders with groundtruth.npz")
    p.add_argument("--out", required=True, help="appearance model to write (.npz)")
    p.add_argument("--frames", help="candidate frames A:B (default: all valid)")
    p.add_argument("--patches", type=_count, default=40,
                   help="patches per limb type (default 40)")
    p.add_argument("--components", type=_count, default=15)
    p.set_defaults(func=cmd_train_appearance)

    p = sub.add_parser("track", help="track a sequence folder")
    p.add_argument("sequence")
    p.add_argument("--out", required=True)
    p.add_argument("--method", choices=METHODS,
                   help="pf: SIR; apf: annealed particle filter (default); ee: the paper's "
                        "end-effector method")
    p.add_argument("--particles", type=_count,
                   help="pose particles (per layer for apf and ee)")
    p.add_argument("--layers", type=_count, help="annealing layers (apf, ee)")
    p.add_argument("--prior", help="motion prior .npz from train-prior, or none (random walk)")
    p.add_argument("--appearance",
                   help="ee's limb eigen-templates: an .npz from train-appearance, initial "
                        "(learned from the first frame, default) or none (edges only)")
    p.add_argument("--init", choices=["groundtruth", "auto"],
                   help="start from the first frame's ground truth, or automatically from the "
                        "2D keypoints (default: ground truth when the sequence has it)")
    p.add_argument("--keypoints",
                   help="2D keypoints: a keypoints2d.npz or an OpenPose/Pose2Sim JSON folder "
                        "(default: the sequence's keypoints2d.npz)")
    p.add_argument("--frames", help="frames A:B to track (first = initialisation)")
    p.add_argument("--seed", type=_seed)
    p.add_argument("--config", help="TOML configuration file (see README)")
    p.add_argument("--no-figures", action="store_true", help="skip plots and overlays")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing output folder (default: refuse a used one)")
    p.add_argument("--resume", action="store_true",
                   help="go on from the checkpoint of an interrupted run (saved every 25 frames)")
    p.add_argument("--threads", type=_threads,
                   help="CPU threads (cores) to use (default: all, or NUMBA_NUM_THREADS); the "
                        "results do not depend on it")
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("detect", help="2D keypoints of every frame (MediaPipe BlazePose)")
    p.add_argument("sequence")
    p.add_argument("--detector", default="mediapipe",
                   help="the 2D detector: mediapipe (default, the only one so far)")
    p.add_argument("--out", help="keypoint file to write (default: SEQ/keypoints2d.npz)")
    p.add_argument("--scale", type=float, default=1.0,
                   help="downscale the images by S in (0, 1] before detection (default 1)")
    p.set_defaults(func=cmd_detect)

    p = sub.add_parser("evaluate", help="HumanEva errors of an output folder")
    p.add_argument("output")
    p.add_argument("sequence")
    p.set_defaults(func=cmd_evaluate)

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
    p.set_defaults(func=cmd_export)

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
    p.add_argument("--image-scale", type=_fraction, default=1.0,
                   help="track at this fraction of the video resolution (e.g. 0.5)")
    p.add_argument("--stature", type=_positive, help="the subject's height, metres")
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
    p.add_argument("--particles-budget", type=_count,
                   help="particles x layers of every method (default: each method's default)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_humaneva_benchmark)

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
    cluster.add_argument("--workers", type=_count,
                         help="processes of the local cluster (default: one per core)")
    p.add_argument("--configs", nargs="+",
                   help="TOML configuration files; every sequence runs under each")
    p.add_argument("--method", choices=METHODS)
    p.add_argument("--particles", type=_count)
    p.add_argument("--layers", type=_count)
    p.add_argument("--prior")
    p.add_argument("--appearance")
    p.add_argument("--init", choices=["groundtruth", "auto"])
    p.add_argument("--frames", help="frames A:B to track (first = initialisation)")
    p.add_argument("--seed", type=_seed)
    p.add_argument("--no-figures", action="store_true", help="skip plots and overlays")
    p.set_defaults(func=cmd_batch)
    return parser


def cmd_batch(args) -> None:
    from functools import partial

    from eetrack.reporting.batch import plan_trials, row_text, run_batch

    configs = [(c and Path(c).stem, _track_config(argparse.Namespace(**vars(args), config=c)))
               for c in args.configs or [None]]
    rows = run_batch(plan_trials(args.sequences, configs), Path(args.out),
                     frames=partial(_frame_range, args.frames), figures=not args.no_figures,
                     scheduler=args.scheduler, workers=args.workers, progress=True)
    print("\n".join(map(row_text, rows)), f"summary in {Path(args.out) / 'batch.md'}", sep="\n")
    failed = sum(r["status"] == "failed" for r in rows)
    if failed:  # exit status 1; 2 is for errors that stop the whole batch
        print(f"eetrack batch: {failed} of {len(rows)} trials failed", file=sys.stderr)
        raise SystemExit(1)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _error_message(err: BaseException) -> str:
    """What :func:`main` prints for an error: eetrack's own messages name the file and problem."""
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        files = " -> ".join(str(f) for f in (err.filename, err.filename2) if f is not None)
        return _one_line(f"{files}: {err.strerror}")
    if isinstance(err, OSError) or (isinstance(err, ValueError) and _raised_in_eetrack(err)):
        return _one_line(err)
    return _one_line(f"internal error: {type(err).__name__}: {err} "
                     "(run with --debug for the traceback)")


def _raised_in_eetrack(err: BaseException) -> bool:
    """Whether eetrack raised ``err`` (its messages are for users), not a library under it."""
    tb = err.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and Path(tb.tb_frame.f_code.co_filename).is_relative_to(
        Path(__file__).parent)


def _warning_format(prog: str):
    """A :func:`warnings.formatwarning` writing one line ``<prog>: warning: <message>``."""
    def format_warning(message, category, filename, lineno, line=None):
        kind = "" if category is UserWarning else f"{category.__name__}: "
        return f"{prog}: warning: {kind}{_one_line(message)}\n"
    return format_warning


def main(argv: list[str] | None = None) -> int:
    """Run the ``eetrack`` command.

    Returns
    -------
    int
        The exit status: 0, 2 for any error (one line on stderr naming the file or option and
        the problem; ``--debug`` raises it instead) or 130 when interrupted (Ctrl-C).
    """
    try:
        args = build_parser().parse_args(argv)
    except _UsageError as err:
        print(f"{err.prog}: error: {_one_line(err)} (see {err.prog} --help)", file=sys.stderr)
        return 2
    prog = " ".join(["eetrack", args.command,
                     *filter(None, [getattr(args, f"{args.command}_command", None)])])
    format_warning, warnings.formatwarning = warnings.formatwarning, _warning_format(prog)
    try:
        args.func(args)
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("eetrack: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        if args.debug:
            raise
        print(f"{prog}: error: {_error_message(err)}", file=sys.stderr)
        return 2
    finally:
        warnings.formatwarning = format_warning
    return 0


if __name__ == "__main__":
    sys.exit(main())
