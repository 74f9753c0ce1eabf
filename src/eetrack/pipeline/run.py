"""One tracking run of a sequence, from its folder to an output folder: what ``eetrack track`` does.

:func:`run_sequence` is the one implementation of a run; ``eetrack track``, ``eetrack batch``
(each trial), ``eetrack demo`` and the benchmark scripts call it. In order:

1. the checks that need no work: the GPU backend (:func:`eetrack.inference.tracker.check_backend`)
   and the output folder (:func:`eetrack.reporting.outputs.check_output_folder`);
2. the sequence folder, opened and validated (a Pose2Sim project is named as such, with the
   command that imports it), and the frames;
3. the 2D keypoints: those given (a ``keypoints2d.npz`` or an OpenPose/Pose2Sim JSON folder), else
   the sequence's own ``keypoints2d.npz``, else, when the run must start from keypoints, the
   detector's (:func:`needs_detection`), which also saves them and the person masks into the
   sequence folder for the next run. Only the run's frames are detected (``--frames``); a later
   run detects the frames it needs that an earlier one did not;
4. tracking (:func:`eetrack.inference.tracker.track`) with a checkpoint beside the output folder
   (``.<out name>.checkpoint``, :func:`eetrack.inference.checkpoint.checkpoint_beside`), from which
   ``resume`` continues an interrupted run bitwise;
5. the outputs (:func:`eetrack.reporting.outputs.write_outputs`), then the checkpoint removed.

With time offsets (``eetrack track --offsets``, :mod:`eetrack.calibration.offsets`) the sequence
is opened in the first camera's time (:meth:`SequenceFolder.open`); the tracked frames are those
that every camera sees (:attr:`SequenceFolder.covered_frames`), and a detection runs on the
cameras' own frames before its keypoints are shifted.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from eetrack.calibration.offsets import read_offsets
from eetrack.config.configfile import to_dict
from eetrack.inference.checkpoint import checkpoint_beside, checkpoint_path
from eetrack.inference.tracker import TrackConfig, check_backend, track
from eetrack.io.frame_sources import own_frames
from eetrack.io.keypoints import (
    KEYPOINTS_FILE,
    KeypointError,
    Keypoints2D,
    detected_frames,
    load_keypoints,
    read_openpose_folder,
)
from eetrack.io.owned_folder import scanned_reason
from eetrack.io.person_masks import MASKS_FILE, MaskError, load_masks
from eetrack.io.plausibility import check_rig
from eetrack.io.sequence import SequenceFolder
from eetrack.motion.prior import load_prior
from eetrack.observation.keypoints.detectors import detect_and_save
from eetrack.observation.limbs.appearance import load_appearance
from eetrack.pipeline.people import check_people, track_people, write_people
from eetrack.reporting.outputs import (
    OutputError,
    check_output_folder,
    complete_report,
    release_output_folder,
    write_outputs,
)

__all__ = ["check_detected", "check_not_in_frames", "covered_selection", "frames_read",
           "given_keypoints", "needs_detection", "run_sequence", "sequence_keypoints"]


def frames_read(sequence: SequenceFolder, selected: range) -> range:
    """The cameras' own frames that the (reference-time) frames ``selected`` read.

    Without time offsets ``selected``; with them, the own frames around each camera's
    ``t - o_c`` (:func:`eetrack.io.frame_sources.own_frames`), from the first to the last.
    """
    if not sequence.time_offsets:
        return range(selected.start, selected.stop)
    ends = [selected.start, selected.stop - 1]
    around = [own_frames(ends, sequence.time_offsets[name], sequence.n_frames)
              for name in sequence.camera_names]
    return range(int(min(lo[0] for lo, *_ in around)), int(max(hi[1] for _, hi, *_ in around)) + 1)


def _detected_before(sequence: SequenceFolder, selected: range) -> bool | None:
    """Whether ``keypoints2d.npz`` covers the frames ``selected`` read; None without one."""
    path = sequence.path / KEYPOINTS_FILE
    if not path.exists():
        return None
    frames = frames_read(sequence, selected)
    return bool(detected_frames(path)[frames.start:frames.stop].all())


def needs_detection(sequence: SequenceFolder, config: TrackConfig, selected: range,
                    given: Keypoints2D | None) -> bool:
    """Whether a run of the frames ``selected`` must detect keypoints before it starts.

    When no keypoints are given, and the sequence's ``keypoints2d.npz`` is a detection of
    other frames (:func:`eetrack.io.keypoints.detected_frames`), or there is none and the run
    starts from keypoints: ``init = "auto"``, or ``init = "default"`` without a valid
    ground-truth pose at the first frame (the default start then triangulates keypoints,
    :mod:`eetrack.inference.start`).
    """
    if given is not None:
        return False
    covered = _detected_before(sequence, selected)
    if covered is not None:
        return not covered
    gt = sequence.groundtruth
    no_truth = gt is None or not gt.valid[selected[0]]
    return config.init == "auto" or (config.init == "default" and no_truth)


def check_detected(path: str | Path | None, frames: range) -> None:
    """Refuse a ``--keypoints`` file that a detection of other frames wrote.

    A ``keypoints2d.npz`` of a run of some frames (:func:`eetrack.io.keypoints.detected_frames`)
    holds nothing in the others: a command that reads ``frames`` would take them for frames
    where nobody was seen.

    Raises
    ------
    KeypointError
        Naming the file, the frames it covers and those needed.
    """
    if path is None or Path(path).is_dir():
        return
    covered = detected_frames(path)
    if not covered[frames.start:frames.stop].all():
        raise KeypointError(
            f"{path}: a detection of {int(covered.sum())} of its {covered.size} frames only (its "
            f"'detected' array: a track --frames run's); frames {frames.start}:{frames.stop} are "
            "needed: give keypoints of those frames (eetrack detect SEQ --out FILE detects "
            "every frame)")


def _masks_beside(path: Path, sequence: SequenceFolder) -> None:
    """The person masks ``eetrack detect --out`` wrote beside a ``--keypoints`` file, for the run.

    Used where the sequence has no ``masks.npz`` of its own and they fit it
    (:meth:`SequenceFolder.checked_masks`); otherwise a warning says why not.
    """
    beside = path.parent / MASKS_FILE
    if not beside.is_file() or (sequence.path / MASKS_FILE).exists():
        return
    try:
        sequence.use_person_masks(sequence.checked_masks(load_masks(beside), beside))
    except MaskError as err:
        warnings.warn(f"not used: {err}", stacklevel=3)


def _to_the_end(keypoints: Keypoints2D, sequence: SequenceFolder, path: Path) -> Keypoints2D:
    """JSON keypoints whose last files come before the sequence's last frame, completed.

    The frames after them get no detection (NaN, confidence 0), with a warning: a JSON folder
    of a trial's first frames serves a ``--frames`` run of those frames.
    """
    n, have = sequence.n_frames, keypoints.n_frames
    if have >= n:
        return keypoints
    warnings.warn(f"{path}: JSON of frames 0-{have - 1}, the sequence has {n}: frames "
                  f"{have}-{n - 1} have no keypoints", stacklevel=3)
    pad = [(0, n - have)] + [(0, 0)] * (keypoints.confidence.ndim - 1)
    return dataclasses.replace(keypoints, xy=np.pad(keypoints.xy, [*pad, (0, 0)],
                                                    constant_values=np.nan),
                               confidence=np.pad(keypoints.confidence, pad))


def given_keypoints(path: str | Path | None, sequence: SequenceFolder) -> Keypoints2D | None:
    """Keypoints given for a run: a ``keypoints2d.npz`` or an OpenPose JSON folder, or None.

    Returned at the sequence's ``image_scale`` (as :attr:`SequenceFolder.keypoints`). A
    ``keypoints2d.npz`` brings the ``masks.npz`` beside it (:func:`_masks_beside`).
    """
    if path is None:
        return None
    path = Path(path)
    keypoints = (_to_the_end(read_openpose_folder(path, sequence.camera_names), sequence, path)
                 if path.is_dir() else load_keypoints(path))
    found = sequence.fitting_keypoints(keypoints, path)
    if path.is_file():
        _masks_beside(path, sequence)
    return found


def sequence_keypoints(sequence: SequenceFolder, path: str | Path | None = None,
                       progress: bool = True) -> Keypoints2D:
    """The keypoints a run would use: those of ``path``, else the sequence's own, else detected.

    Detection (:func:`eetrack.observation.keypoints.detectors.detect_and_save`) saves them into
    the sequence folder for the next command; a ``keypoints2d.npz`` of some frames only (a
    ``track --frames`` run's) is completed first.
    """
    check_detected(path, range(sequence.n_frames))
    given = given_keypoints(path, sequence)
    if given is None and not _detected_before(sequence, range(sequence.n_frames)):
        return detect_and_save(sequence, progress=progress)
    return given if given is not None else sequence.keypoints


def covered_selection(selected: range, sequence: SequenceFolder) -> range:
    """The selected frames that every camera sees (with time offsets), with a warning if fewer.

    Raises
    ------
    ValueError
        If fewer than two selected frames are seen by every camera.
    """
    covered = sequence.covered_frames
    kept = [t for t in selected if t in covered]
    if len(kept) < 2:
        raise ValueError(f"the time offsets {sequence.time_offsets} leave {len(kept)} of the "
                         f"selected frames {selected.start}:{selected.stop} seen by every camera "
                         f"(frames {covered.start}:{covered.stop}); tracking needs at least 2")
    if len(kept) < len(selected):
        warnings.warn(f"tracking frames {kept[0]}:{kept[-1] + 1} of the selected "
                      f"{selected.start}:{selected.stop}: the others are outside a camera's "
                      f"video under the time offsets", stacklevel=2)
    return range(kept[0], kept[-1] + 1, selected.step)


def check_not_in_frames(out: Path, sequence: Path) -> None:
    """Refuse an output folder inside the sequence's ``images/`` or ``videos/``.

    Every folder there is read as a camera (and every video as one): an output in it would make
    the sequence unreadable for the next run (:func:`eetrack.io.owned_folder.scanned_reason`).
    """
    reason = scanned_reason(out, {f"the sequence's {sub}/ folder, whose folders are read as "
                                  "cameras": sequence / sub for sub in ("images", "videos")})
    if reason is not None:
        raise OutputError(f"{out}: {reason}; choose another --out")


def _detected(seq: SequenceFolder, selected: range, progress: bool) -> Keypoints2D:
    """The detector's keypoints (and masks) of the cameras' own frames ``selected`` reads."""
    frames = frames_read(seq, selected)
    if not seq.time_offsets:
        return detect_and_save(seq, progress=progress, frames=frames)
    with SequenceFolder.open(seq.path) as own:
        found = seq.in_reference_time(detect_and_save(own, progress=progress, frames=frames))
        if not (seq.path / MASKS_FILE).exists() and own.person_masks is not None:
            seq.use_person_masks(own.person_masks)  # a read-only folder: kept for this run
    return found


def _checked(out: Path, sequence: Path, config: TrackConfig, keypoints, offsets, inputs,
             overwrite: bool, resume: bool, people: str) -> dict | None:
    """The checks of :func:`run_sequence` before any work; the time offsets to use."""
    check_people(people, resume)
    if resume and not overwrite and complete_report(out) is not None and not os.path.lexists(
            checkpoint_path(out)):
        raise OutputError(f"{out}: holds a finished run and no checkpoint of an interrupted "
                          "one: nothing to resume (pass --overwrite to run it again)")
    check_backend(config)  # before the keypoint detection and any output
    check_not_in_frames(out, sequence)
    if config.prior != "none":
        load_prior(config.prior)  # a missing or unusable model: one line, before the detection
    if config.appearance not in ("none", "initial"):
        load_appearance(config.appearance)
    models = [m for m in (config.prior, config.appearance) if m not in ("none", "initial")]
    offsets_file = offsets if isinstance(offsets, str | Path) else None
    check_output_folder(out, overwrite, inputs=[
        Path(p) for p in (sequence, keypoints, offsets_file, *inputs, *models) if p])
    return read_offsets(offsets_file) if offsets_file else offsets


def _tracked(seq: SequenceFolder, config: TrackConfig, selected: range, given, saving,
             progress: bool):
    """:func:`eetrack.inference.tracker.track`; on Ctrl-C, where its checkpoint is kept."""
    try:
        return track(seq, config, selected, progress=progress, keypoints=given,
                     checkpoint=saving)
    except KeyboardInterrupt:
        if progress and saving.path.is_file():
            print(f"the run's checkpoint is kept in {saving.path}: the same command with "
                  "--resume continues it", file=sys.stderr)
        elif progress:
            print(f"interrupted before the first checkpoint (one every {saving.every} frames): "
                  "nothing to resume, the run starts again from its first frame",
                  file=sys.stderr)
        raise


def _say_resume(saving, progress: bool) -> None:
    """With ``progress``: whether the run goes on from a checkpoint, or replaces one."""
    if not progress:
        return
    if not saving.resume:
        if os.path.lexists(saving.path):  # its first save replaces the interrupted run's
            print(f"{saving.path}: the checkpoint of an interrupted run; this run starts from "
                  "the first frame and replaces it (Ctrl-C and run again with --resume to "
                  "continue it instead)", file=sys.stderr)
        return
    if os.path.lexists(saving.path):
        saving.load()  # refused in one line before anything is said about it
        print(f"resuming the interrupted run from its checkpoint {saving.path}: the frames it "
              "saved are not tracked again", file=sys.stderr)
    else:
        print(f"--resume: no checkpoint of an interrupted run ({saving.path}): tracking from "
              "the first frame", file=sys.stderr)


def run_sequence(sequence: str | Path, config: TrackConfig, out: str | Path, *,
                 frames: Callable[[int], range] | None = None,
                 keypoints: str | Path | None = None, figures: bool = True,
                 resume: bool = False, overwrite: bool = False, progress: bool = True,
                 inputs: Iterable[str | Path | None] = (),
                 offsets: str | Path | dict | None = None, people: str = "one") -> dict:
    """Track a sequence folder into an output folder, as ``eetrack track`` does.

    Parameters
    ----------
    sequence : str or Path
        The sequence folder.
    config : TrackConfig
    out : str or Path
        The output folder to write (docs/conventions.md).
    frames : callable, optional
        Given the sequence's frame count, the frames to track (for example
        ``functools.partial(eetrack.cli.arguments.frame_range, "0:100")``); default all.
    keypoints : str or Path, optional
        2D keypoints instead of the sequence's own: a ``keypoints2d.npz`` or a JSON folder.
    figures : bool
        Also draw the figures and overlays of the output folder.
    resume : bool
        Continue the checkpoint of an interrupted run of the same configuration, sequence and
        frames (refused for another run); without one, start from the beginning.
    overwrite : bool
        Replace an earlier eetrack output in ``out`` (never a folder of other files, an input
        or a folder holding one: :func:`eetrack.reporting.outputs.check_output_folder`).
    progress : bool
        Show progress bars (detection, tracking).
    inputs : iterable of str or Path
        Other files the run reads (a configuration file), which ``out`` must not be or hold;
        the sequence, the keypoints, the prior and the appearance model are added here.
    offsets : str, Path or dict, optional
        The cameras' time offsets: an offsets file (``eetrack sync``) or camera name to frames.
        Frame t of camera c is then its own frame ``t - o_c`` (interpolated), ``frames`` count
        the first camera's frames, and only the frames every camera sees are tracked.
    people : {"one", "all"}
        All: every person, each with its identity (:func:`eetrack.pipeline.people.track_people`).

    Returns
    -------
    dict
        The run's ``report.json``.

    Raises
    ------
    ValueError
        With one line naming the file or option, for anything that stops the run (the output
        folder, the sequence, the keypoints, the detector, the checkpoint, the backend).
    """
    out = Path(out)
    time_offsets = _checked(out, Path(sequence), config, keypoints, offsets, inputs, overwrite,
                            resume, people)
    try:  # the claim (and lock) of out is released also when the run stops early
        with SequenceFolder.open(sequence, time_offsets) as seq:
            check_rig(seq.cameras, seq.path / "calibration.toml")  # before the detection
            selected = range(seq.n_frames) if frames is None else frames(seq.n_frames)
            if seq.time_offsets:
                selected = covered_selection(selected, seq)
            check_detected(keypoints, frames_read(seq, selected))
            given = given_keypoints(keypoints, seq)
            if people == "all":
                return write_outputs(out, seq, config, track_people(
                    seq, config, selected, given, progress), figures=figures, write=write_people)
            if needs_detection(seq, config, selected, given):
                given = _detected(seq, selected, progress)
            out.parent.mkdir(parents=True, exist_ok=True)
            fingerprint = to_dict(config) | ({"time_offsets": seq.time_offsets}
                                             if seq.time_offsets else {})
            saving = checkpoint_beside(out, fingerprint, seq.path, selected, resume,
                                       keypoints=keypoints,
                                       keypoint_frames=frames_read(seq, selected))
            _say_resume(saving, progress)
            result = _tracked(seq, config, selected, given, saving, progress)
            report = write_outputs(out, seq, config, result, figures=figures)
        saving.remove()
    finally:
        release_output_folder(out)
    return report
