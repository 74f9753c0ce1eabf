"""The ``eetrack`` command's commands: each ``cmd_<name>(args)`` runs one (:mod:`eetrack.cli`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from functools import partial
from pathlib import Path

from eetrack.cli.arguments import frame_range, frame_slice, names

__all__ = ["cmd_batch", "cmd_calibrate_board", "cmd_calibrate_keypoints", "cmd_demo",
           "cmd_detect", "cmd_evaluate", "cmd_export", "cmd_humaneva_benchmark",
           "cmd_humaneva_convert", "cmd_import_pose2sim", "cmd_sync", "cmd_synth", "cmd_track",
           "cmd_train_appearance", "cmd_train_prior", "cmd_view"]


def _track_config(args):
    from eetrack.config.configfile import load_config
    from eetrack.inference.tracker import TrackConfig

    overrides = {k: v for k, v in (("method", args.method), ("particles", args.particles),
                                   ("layers", args.layers), ("seed", args.seed),
                                   ("init", args.init), ("prior", args.prior),
                                   ("appearance", args.appearance)) if v is not None}
    return load_config(TrackConfig, args.config, overrides)


def _print_report(report: dict, out: Path) -> None:
    line = (f"{report['method']}: {len(report['frames'])} frames, "
            f"{report['seconds_per_frame']:.3f} s/frame, "
            f"{report['likelihood_evaluations_per_frame']:.0f} likelihood evaluations/frame")
    first, usual = report.get("seconds_first_frame"), report.get("seconds_per_frame_median")
    if first is not None and usual is not None and first > max(5.0, 5 * usual):
        line += (f"\n(the first frame took {first:.1f} s, the median {usual:.3f} s: most likely "
                 "numba compiling its kernels on a first run; later runs read its cache)")
    if report.get("mean_error_mm") is not None:
        line += (f"\nmean joint error {report['mean_error_mm']:.1f} mm "
                 f"(worst frame {report['max_frame_error_mm']:.1f} mm)")
    print(line)
    if "keypoints" in report and report["keypoints"] is None:
        print("no 2D keypoints: tracked from the images alone, from the ground truth's first "
              "frame (the paper's setting); `eetrack detect SEQ` first, or --init auto, adds the "
              "keypoint term, the recovery and the offline refinement (on a render 86 against 32 "
              "mm: docs/commands.md)")
    lost = report.get("lost_frames") or []
    limit = report.get("configuration", {}).get("recovery", {}).get("lost_mm")
    if lost:  # said here, not only in report.json
        far = "far" if limit is None else f"more than {limit:g} mm"
        print(f"the pose was {far} from the triangulated keypoints in "
              f"{len(lost)} frame{'s' * (len(lost) > 1)} ({', '.join(map(str, lost[:10]))}"
              f"{' ...' if len(lost) > 10 else ''}): part of the filter was restarted from them "
              "there (with 2-3 cameras a few such frames are usual; many in a row: check them)")
    start, frames = (report.get("start") or {}).get("frame"), report["frames"]
    if start is not None and frames and start > frames[0]:
        last = frames[frames.index(start) - 1]
        which = f"frame {last} has" if last == frames[0] else f"frames {frames[0]}-{last} have"
        print(f"{which} no keypoints that triangulate the pelvis, hips and thorax: the run "
              f"started at frame {start} and tracked back from it")
    tracked = [f for f in frames if f != start]  # the frames with a disagreement entry
    first = next(((f, h) for f, h in zip(tracked, report.get("keypoint_disagreement_mm") or [],
                                         strict=False) if h is not None), None)
    if first is not None and limit is not None and first[1] > limit:
        print(f"the keypoints disagree with the tracked pose by {first[1]:.0f} mm at frame "
              f"{first[0]}, the first tracked after the start (more than [recovery] lost_mm = "
              f"{limit:g}): check the keypoints or the start")
    print(f"results in {out}")


def cmd_synth(args) -> None:
    """``eetrack synth``: render a procedural or mocap-driven walk."""
    from eetrack.synthetic.gait import STYLES
    from eetrack.synthetic.sequences import synthesize, synthesize_from_mocap

    if args.style not in STYLES:
        raise ValueError(f"--style {args.style}: not a gait style (one of {', '.join(STYLES)})")
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must look like 640x480, got {args.size!r}") from None
    if min(w, h) < 16:
        raise ValueError(f"--size must be at least 16x16 pixels, got {args.size!r}")
    common = dict(n_cameras=args.cameras, seed=args.seed, fps=args.fps,
                  distortion=args.distortion, size=(w, h), progress=True)
    if args.motion:
        if args.style != "walk":
            raise ValueError(f"--style {args.style} is a procedural gait's: it does not apply to "
                             f"--motion {args.motion}")
        path = synthesize_from_mocap(args.out, args.motion, n_frames=args.frames,
                                     joint_map=args.joint_map, **common)
    else:
        path = synthesize(args.out, n_frames=args.frames or 100, style=args.style, **common)
    print(f"wrote sequence {path}")


def cmd_train_prior(args) -> None:
    """``eetrack train-prior``: learn the PCA motion prior from BVH files."""
    from eetrack.training.prior import train_prior

    _, report = train_prior(args.mocap, args.out, components=args.components, fps=args.fps,
                            body=args.body, joint_map=args.joint_map)
    print(report)


def cmd_track(args) -> None:
    """``eetrack track``: track a sequence folder into an output folder."""
    from eetrack.pipeline.run import run_sequence

    if args.threads is not None:
        from numba import set_num_threads
        set_num_threads(args.threads)
    report = run_sequence(args.sequence, _track_config(args), args.out,
                          frames=partial(frame_range, args.frames), keypoints=args.keypoints,
                          figures=not args.no_figures, resume=args.resume,
                          overwrite=args.overwrite, inputs=[args.config], offsets=args.offsets,
                          people=args.people)
    if args.people == "all":
        _print_people(report, Path(args.out))
    else:
        _print_report(report, Path(args.out))


def _print_people(report: dict, out: Path) -> None:
    """The lines of a run of several people (:mod:`eetrack.pipeline.people`)."""
    people = report["people"]
    who = "1 person" if len(people) == 1 else f"{len(people)} people"
    print(f"{report['method']}: {who}, {len(report['frames'])} frames, "
          f"{report['seconds_per_frame']:.3f} s/frame "
          f"({report['seconds_per_person_frame']:.3f} s per person and frame)")
    scores = {s["id"]: s for s in report.get("scores", [])}
    for person in people:
        score = scores.get(person["id"], {})
        error = (f", mean joint error {score['mean_error_mm']:.1f} mm against truth person "
                 f"{score['truth_id']}" if score.get("truth_id") is not None else "")
        if "folder" not in person:
            continue  # said in the notes
        first, last = person["tracked_frames"]
        print(f"person {person['id']}: frames {first}-{last}{error} -> {out / person['folder']}")
    for note in report["notes"]:
        print(note)
    print(f"results in {out}")


def cmd_calibrate_keypoints(args) -> None:
    """``eetrack calibrate keypoints``: extrinsics from the person's keypoints."""
    from eetrack.pipeline.keypoint_calibration import calibrate_sequence

    result = calibrate_sequence(args.sequence, args.out, intrinsics=args.intrinsics,
                                stature_m=args.stature, keypoints=args.keypoints,
                                overwrite=args.overwrite)
    for cam in result.cameras:
        x, y, z = cam.centre
        print(f"{cam.name}: RMS {result.rms_px[cam.name]:.2f} px, centre ({x:.3f}, {y:.3f}, "
              f"{z:.3f}) m")
    print(f"calibration of {len(result.frames)} frames written to {args.out}")


def cmd_sync(args) -> None:
    """``eetrack sync``: the cameras' time offsets from the keypoints."""
    from eetrack.pipeline.sync import sync_sequence

    result = sync_sequence(args.sequence, args.out, keypoints=args.keypoints,
                           max_offset=args.max_offset, overwrite=args.overwrite)
    for name, offset, sigma in zip(result.camera_names, result.offsets, result.uncertainty,
                                   strict=True):
        print(f"{name}: offset {offset:+.2f} frames (+- {sigma:.2f})")
    print(f"offsets written to {args.out}")


def cmd_import_pose2sim(args) -> None:
    """``eetrack import pose2sim``: a Pose2Sim project as a sequence folder."""
    from eetrack.datasets.pose2sim import import_pose2sim

    out = import_pose2sim(args.project, args.out, calibration=args.calibration,
                          as_groundtruth=args.reference_as_groundtruth, link=args.link,
                          image_scale=args.image_scale, stature_m=args.stature,
                          fps=args.fps)
    from eetrack.io.keypoints import KEYPOINTS_FILE
    from eetrack.io.sequence import SequenceFolder

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a reader's notes (padded frames) come again in track
        with SequenceFolder.open(out) as seq:
            found = (f"{len(seq.camera_names)} cameras ({', '.join(seq.camera_names)}), "
                     f"{seq.n_frames} frames at {seq.fps:g} fps")
            truth = "its 3D result as the ground truth" if seq.groundtruth is not None else (
                "its 3D result in reference/" if (out / "reference").is_dir() else
                "no 3D result")
    keypoints = ("the keypoints of its pose/ JSON" if (out / KEYPOINTS_FILE).is_file() else
                 "no keypoints (no pose/ JSON): eetrack track detects them with BlazePose")
    print(f"sequence folder written to {out}: {found}; {keypoints}; {truth}")


def _check_output(path, inputs, overwrite: bool, option: str) -> Path:
    """A new output file ``path``: writable, not an input, not there unless ``overwrite``."""
    from eetrack.io.safe_write import check_not_input, check_target

    path = check_target(path)
    check_not_input(path, inputs)
    if path.exists() and not overwrite:
        raise ValueError(f"{option} {path}: exists; pass --overwrite to replace it")
    return path


def cmd_calibrate_board(args) -> None:
    """``eetrack calibrate board``: cameras from a calibration board in their frames."""
    from eetrack.calibration.board import calibrate_board
    from eetrack.calibration.detect import CalibrationFailed, detect_camera
    from eetrack.calibration.report import calibration_metadata, report_text, summary_lines
    from eetrack.geometry.boards import parse_board
    from eetrack.io.calibration import (
        calibration_format,
        write_calibration_toml,
        write_pose2sim_toml,
    )
    from eetrack.io.frame_sources import probe_source
    from eetrack.io.safe_write import write_text

    board = parse_board(args.board)
    kind = calibration_format(args.out, args.format)
    out = _check_output(args.out, args.inputs, args.overwrite, "--out")
    report = (_check_output(args.report, args.inputs, args.overwrite, "--report")
              if args.report else None)
    if report is not None and report.resolve() == out.resolve():
        raise ValueError(f"--report {report}: is the --out file")
    if len(args.inputs) < 2:
        raise CalibrationFailed(f"{len(args.inputs)} camera given: a calibration needs at least "
                                "two (one image folder or video per camera)")
    for path in args.inputs:  # every input readable before any detection
        probe_source(Path(path))
    detections = []
    for path in args.inputs:
        found = detect_camera(path, board, step=args.frame_step)
        print(f"{found.name}: board in {len(found.frames)} of {found.n_frames} frames",
              flush=True)
        detections.append(found)
    cal = calibrate_board(detections, board, floor=args.floor)
    if report is not None:
        write_text(report, report_text(cal, " ".join(["eetrack", *sys.argv[1:]])))
    if kind == "pose2sim":
        write_pose2sim_toml(out, cal.cameras, error_px=cal.bundle.rms)
    else:
        write_calibration_toml(out, cal.cameras, calibration_metadata(cal))
    print("\n".join(summary_lines(cal)))
    print(f"calibration ({kind}) written to {out}" + (f", report to {report}" if report else ""))


def cmd_detect(args) -> None:
    """``eetrack detect``: 2D keypoints and person masks of every frame."""
    from eetrack.io.keypoints import KEYPOINTS_FILE, partial_detection, save_keypoints
    from eetrack.io.person_masks import MASKS_FILE, save_masks
    from eetrack.io.safe_write import check_target
    from eetrack.io.sequence import SequenceFolder
    from eetrack.observation.keypoints.detectors import (
        DetectorUnavailable,
        detect_and_save,
        detect_sequence,
    )

    out = Path(args.out) if args.out else Path(args.sequence) / KEYPOINTS_FILE
    with SequenceFolder.open(args.sequence) as seq:
        if not out.parent.is_dir():
            raise ValueError(f"--out {out}: no such folder {out.parent}")
        check_target(out)  # before the detection: no link written through
        if (not args.out and not args.overwrite and args.scale == 1.0 and out.is_file()
                and partial_detection(out)):  # a track --frames run's: completed
            start = time.perf_counter()
            keypoints = detect_and_save(seq, progress=True)
            print(f"{out}: the frames it lacked detected; {keypoints.n_frames} frames x "
                  f"{keypoints.n_cameras} cameras in {time.perf_counter() - start:.0f} s")
            return
        for kept in (out, out.parent / MASKS_FILE):
            if kept.exists() and not args.overwrite:
                raise ValueError(f"{kept}: exists (an earlier detection or an import's "
                                 "keypoints); pass --overwrite to replace it, or give --out")
        start = time.perf_counter()
        try:
            found = detect_sequence(seq, args.detector, scale=args.scale, progress=True,
                                    processes=None)
        except DetectorUnavailable as err:  # a missing package: exit 2, one line
            raise ValueError(str(err)) from None
        seconds = time.perf_counter() - start
    keypoints = found.keypoints
    save_masks(out.parent / MASKS_FILE, found.masks)
    save_keypoints(out, keypoints)
    seen = (keypoints.confidence > 0).any(axis=-1).mean()
    print(f"{keypoints.n_frames} frames x {keypoints.n_cameras} cameras: a person in "
          f"{seen:.1%} of the images, {seconds / keypoints.n_frames:.3f} s/frame; "
          f"keypoints in {out}, person masks in {out.parent / MASKS_FILE}")


def cmd_evaluate(args) -> None:
    """``eetrack evaluate``: the HumanEva errors of an output folder."""
    from eetrack.export.exports import check_same_sequence
    from eetrack.io.sequence import SequenceFolder
    from eetrack.reporting.outputs import evaluate_result, load_joints, read_report
    from eetrack.reporting.people_evaluation import people_run

    if people_run(args.output) is not None:
        _evaluate_people(args)
        return
    joints, frames = load_joints(Path(args.output))
    report = read_report(Path(args.output)) or {}
    with SequenceFolder.open(args.sequence) as seq:
        check_same_sequence(report, Path(args.output) / "report.json", seq.camera_names,
                            seq.path)
        if seq.groundtruth is None:
            raise ValueError(f"{args.sequence} has no groundtruth.npz to evaluate against")
        if frames.max() >= seq.n_frames:
            raise ValueError(f"{args.output} has frames up to {frames.max()} but "
                             f"{args.sequence} has {seq.n_frames}")
        summary = evaluate_result(joints, frames, seq.groundtruth)
    print(json.dumps({k: summary[k] for k in ("mean_error_mm", "max_frame_error_mm",
                                              "mean_error_relative_mm", "per_joint_error_mm")
                      if k in summary}, indent=2))


def _evaluate_people(args) -> None:
    """``eetrack evaluate`` of a run of several people: each against the truth it matches."""
    from eetrack.datasets.people_truth import PEOPLE_TRUTH_FILE, PeopleTruth
    from eetrack.export.exports import check_same_sequence
    from eetrack.io.sequence import SequenceFolder
    from eetrack.reporting.people_evaluation import load_people, people_run, score_people

    joints, frames, ids = load_people(Path(args.output))
    with SequenceFolder.open(args.sequence) as seq:
        check_same_sequence(people_run(args.output), Path(args.output) / "report.json",
                            seq.camera_names, seq.path)
        if (seq.path / PEOPLE_TRUTH_FILE).is_file():
            truth = PeopleTruth.load(seq.path / PEOPLE_TRUTH_FILE)
        elif seq.groundtruth is not None:
            truth = PeopleTruth(seq.groundtruth.joints[None], valid=seq.groundtruth.valid[None])
        else:
            raise ValueError(f"{args.sequence} has no groundtruth.npz or {PEOPLE_TRUTH_FILE} "
                             "to evaluate against")
        if frames.max() >= truth.n_frames:
            raise ValueError(f"{args.output} has frames up to {frames.max()} but "
                             f"{args.sequence} has {truth.n_frames}")
        print(json.dumps({"people": score_people(joints, frames, ids, truth)}, indent=2))


def cmd_export(args) -> None:
    """``eetrack export``: an output folder as TRC, C3D, BVH, CSV or a video."""
    from eetrack.reporting.people_evaluation import refuse_people

    refuse_people(Path(args.output), "eetrack export")
    if args.format == "video":
        from eetrack.export.video import export_video

        result = export_video(args.output, args.out, args.sequence, args.fps,
                              groundtruth=not args.no_groundtruth, overwrite=args.overwrite)
        print(f"wrote {result['path']}: {result['frames']} frames at {result['fps']:g} fps, "
              f"codec {result['codec']}")
        return
    from eetrack.export.exports import export

    result = export(args.output, args.format, args.out, args.sequence, args.fps,
                    overwrite=args.overwrite)
    print(f"wrote {result['path']}: {result['frames']} frames at {result['fps']:g} fps "
          f"(from {result['fps_source']})")
    if "max_error_mm" in result:
        print(f"the BVH skeleton reproduces the tracked joints within "
              f"{result['max_error_mm']:.2g} mm")


def cmd_demo(args) -> None:
    """``eetrack demo``: render a walk and track it with ``apf`` and ``ee``."""
    from eetrack.io.owned_folder import replacing_folder

    # only an earlier eetrack output is replaced; a demo that did not finish leaves the folder
    # as it was (an older demo is moved aside while it runs, and back)
    with replacing_folder(Path(args.out), args.overwrite, kind="demo", in_place=True) as out:
        _demo(args, out)


def _demo(args, out: Path) -> None:
    """The steps of :func:`cmd_demo` into the new folder ``out``."""
    from eetrack.export.viewer import write_viewer
    from eetrack.inference.tracker import TrackConfig
    from eetrack.io.sequence import SequenceFolder, body_shape_for
    from eetrack.motion.prior import save_prior
    from eetrack.pipeline.run import run_sequence
    from eetrack.synthetic.sequences import synthesize
    from eetrack.training.prior import procedural_prior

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
        report = run_sequence(seq_path, config, out / name)
        _print_report(report, out / name)
        print(f"3D viewer: {write_viewer(out / name, sequence=seq_path)}")  # the run in 3D
    print(f"demo finished in {time.perf_counter() - start:.0f} s")


def cmd_view(args) -> None:
    """``eetrack view``: the 3D viewer page of an output folder (and its screenshot)."""
    from eetrack.export.viewer import screenshot, write_viewer
    from eetrack.reporting.people_evaluation import refuse_people

    refuse_people(Path(args.output), "eetrack view")

    try:
        size = tuple(int(v) for v in args.size.lower().split("x"))
    except ValueError:
        size = ()
    if len(size) != 2 or min(size) < 64:
        raise ValueError(f"--size must look like 1280x720 (at least 64x64), got {args.size!r}")
    path = write_viewer(args.output, args.out, args.sequence, overwrite=args.overwrite)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): open it in a web browser")
    if args.screenshot:
        shot = screenshot(path, args.screenshot, frame=args.frame, size=size,
                          overwrite=args.overwrite)
        print(f"wrote {shot}")


def cmd_train_appearance(args) -> None:
    """``eetrack train-appearance``: the limbs' eigen-templates."""
    from eetrack.training.appearance import save_eigen_figure, train_appearance

    frames = frame_slice(args.frames) if args.frames else None
    model, report = train_appearance(args.sequences, args.out, frames=frames,
                                     n_patches=args.patches, components=args.components)
    figure = save_eigen_figure(model, Path(args.out).with_suffix(".png"))
    print(report)
    print(f"eigen-templates (Fig. 3) in {figure}")


def cmd_humaneva_convert(args) -> None:
    """``eetrack humaneva convert``: a HumanEva-I trial as a sequence folder."""
    from eetrack.datasets.humaneva.convert import convert

    path = convert(args.root, subject=args.subject, action=args.action, trial=args.trial,
                   cameras=names(args.cameras), frames=args.frames, out=args.out)
    print(f"wrote sequence {path}")


def cmd_humaneva_benchmark(args) -> None:
    """``eetrack humaneva benchmark``: the HumanEva-I protocol's errors."""
    from eetrack.reporting.humaneva_benchmark import run_benchmark

    report = run_benchmark(args.root, subject=args.subject, action=args.action,
                           trial=args.trial, cameras=names(args.cameras), frames=args.frames,
                           out=args.out, methods=names(args.methods),
                           particles_budget=args.particles_budget, seed=args.seed,
                           progress=True)
    for note in report["notes"]:
        print(f"note: {note}")
    for method, result in report["methods"].items():
        print(f"{method}: official error {result['official_error_mm']:.1f} mm, "
              f"pelvis-relative {result['official_relative_error_mm']:.1f} mm")
    print(f"report in {Path(args.out) / 'benchmark.md'}")


def cmd_batch(args) -> None:
    """``eetrack batch``: many sequences and configurations on a Dask cluster."""
    from eetrack.inference.tracker import check_backend
    from eetrack.pipeline.batch import plan_trials, row_text, run_batch

    configs = [(c and Path(c).stem, _track_config(argparse.Namespace(**vars(args), config=c)))
               for c in args.configs or [None]]
    if args.scheduler is None:  # local workers: this machine's GPU (a cluster's is not here)
        for _, config in configs:
            check_backend(config)
    rows = run_batch(plan_trials(args.sequences, configs, args.offsets), Path(args.out),
                     frames=partial(frame_range, args.frames), figures=not args.no_figures,
                     scheduler=args.scheduler, workers=args.workers, progress=True)
    print("\n".join(map(row_text, rows)), f"summary in {Path(args.out) / 'batch.md'}", sep="\n")
    failed = sum(r["status"] == "failed" for r in rows)
    if failed:  # exit status 1; 2 is for errors that stop the whole batch
        print(f"eetrack batch: {failed} of {len(rows)} trials failed", file=sys.stderr)
        raise SystemExit(1)
