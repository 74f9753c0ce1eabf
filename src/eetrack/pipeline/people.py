"""Every person in view, each with its identity: what ``eetrack track --people all`` does.

:func:`track_people` runs inside :func:`eetrack.pipeline.run.run_sequence` (which checks the
output folder and opens the sequence first):

1. the detections of several people: the keypoints given (OpenPose / Pose2Sim JSON holds
   ``people[]``), else the sequence's ``keypoints2d_people.npz``, else its ``keypoints2d.npz``
   unless the one-person BlazePose wrote it (an import's JSON), else the built-in detector run
   per person's region (:func:`eetrack.observation.keypoints.people_detector.detect_people`),
   saved into the sequence for the next run;
2. their association across views and over time
   (:func:`eetrack.observation.keypoints.association.associate`): the people, their identities,
   first and last frames, and in every frame and view the detection of each;
3. one run of the tracker per person (:func:`eetrack.inference.tracker.track`, unchanged) on
   that person's own detections, from its own automatic start (the body measured on its own
   frames, :mod:`eetrack.inference.start`), from its first frame whose keypoints triangulate the
   trunk to its last frame.

The other people are not masked out of a person's image likelihood: an arm hidden behind
another person has no keypoints in that view (the association gives that view's detection to
the person in front), but the edges there are the other person's. Occluder masks drawn from the
other people's triangulated joints (no edges, distance 0 and foreground behind them) were
tried and made a person's error larger, not smaller (docs/multi-person.md).

The foreground is chosen per person at its start as in a one-person run (``[features]
foreground = "auto"``): a sequence's ``masks.npz`` holds one person's masks, which that choice
refuses for another person (:meth:`eetrack.observation.image.features.FeatureExtractor.
choose_foreground`).

:func:`write_people` writes the output folder: ``joints.npz`` with ``joints`` (P, T, 15, 3), NaN
where a person is not tracked, ``frames`` (T,) and ``person_ids`` (P,); ``report.json`` with
``"people": [{"id", "first_frame", "last_frame", "folder", ...}]``; and per person a folder
``person_<id>/`` that is a complete one-person output (joints, report, configuration, overlays),
which ``eetrack export``, ``view`` and ``evaluate`` take as any other; with figures,
``overlays/`` with every person's skeleton in its own colour
(:func:`eetrack.reporting.people_overlays.save_people_overlays`).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eetrack.config.configfile import save_config, to_dict
from eetrack.datasets.people_truth import PEOPLE_TRUTH_FILE, PeopleTruth
from eetrack.geometry.body import JOINT_NAMES
from eetrack.inference.run_state import TrackResult
from eetrack.inference.start import first_rooted
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.calibration import calibration_digest
from eetrack.io.keypoints import Keypoints2D, detected_frames, load_keypoints, save_keypoints
from eetrack.io.safe_write import WriteError
from eetrack.observation.keypoints.association import (
    PeopleAssociation,
    PersonTrack,
    associate,
    person_keypoints,
)
from eetrack.observation.keypoints.detectors import DetectorUnavailable
from eetrack.observation.keypoints.keypoint_term import subject_keypoints
from eetrack.observation.keypoints.people_detector import PEOPLE_KEYPOINTS_FILE, detect_people
from eetrack.reporting.outputs import sequence_fields, write_files
from eetrack.reporting.people_evaluation import score_people
from eetrack.reporting.people_overlays import save_people_overlays

__all__ = ["PEOPLE", "PeopleResult", "check_people", "people_keypoints", "track_people",
           "write_people"]

#: The values of ``--people``: the most prominent person (the default run), or everyone.
PEOPLE = ("one", "all")


@dataclass(frozen=True, eq=False)
class PeopleResult:
    """The runs of every person of a sequence.

    Attributes
    ----------
    frames : ndarray of shape (T,) int
        The frames asked for.
    people : list of PersonTrack
        Every person the association found, in the order of their ids.
    runs : list of TrackResult or None
        Per person, its run (None: not tracked, ``notes`` says why).
    notes : list of str
        What was not tracked and why.
    association : PeopleAssociation
    seconds : float
        Wall time of the runs (detection and association not included).
    """

    frames: np.ndarray
    people: list
    runs: list
    notes: list
    association: PeopleAssociation
    seconds: float

    @property
    def joints(self) -> np.ndarray:
        """Every person's joints over ``frames``, (P, T, 15, 3), NaN where not tracked."""
        out = np.full((len(self.people), len(self.frames), len(JOINT_NAMES), 3), np.nan)
        row = {int(t): r for r, t in enumerate(self.frames)}
        for p, run in enumerate(self.runs):
            if run is not None:
                out[p, [row[int(t)] for t in run.frames]] = run.joints
        return out


def people_keypoints(sequence, given: Keypoints2D | None, progress: bool,
                     selected: range | None = None) -> Keypoints2D:
    """The detections of several people (step 1 of the module docstring), at image scale.

    The built-in detector runs on the frames ``selected`` (default all) and saves what it found
    for the next run with the frames it covers (:func:`eetrack.io.keypoints.detected_frames`);
    a later run of frames it does not cover detects them again, from the first frame either
    run needs to the last (the association runs in step with the detection, frame after frame).
    """
    if given is not None:
        return given
    path = sequence.path / PEOPLE_KEYPOINTS_FILE
    wanted = range(sequence.n_frames) if selected is None else range(selected.start,
                                                                       selected.stop)
    covered = detected_frames(path) if path.exists() else None
    if covered is not None and covered[wanted.start:wanted.stop].all():
        return sequence.fitting_keypoints(load_keypoints(path), path)
    own = sequence.keypoints  # an import's OpenPose JSON holds everybody; BlazePose's one person
    if own is not None and own.detector != "mediapipe":
        return own
    if covered is not None and covered.size == sequence.n_frames and covered.any():
        before = np.flatnonzero(covered)  # one pass over both runs' frames
        wanted = range(min(wanted.start, before[0]), max(wanted.stop, before[-1] + 1))
    try:
        found = detect_people(sequence, progress=progress, frames=wanted)
    except DetectorUnavailable as err:
        raise ValueError(f"{sequence.path}: --people all needs 2D keypoints of every person and "
                         f"{err}; or give --keypoints (OpenPose/Pose2Sim JSON)") from None
    detected = np.zeros(sequence.n_frames, dtype=bool)
    detected[wanted.start:wanted.stop] = True
    try:
        save_keypoints(path, found, None if detected.all() else detected)
    except (OSError, WriteError) as err:
        print(f"{path}: cannot be saved ({getattr(err, 'strerror', None) or err}); the "
              "detections serve this run only", file=sys.stderr)
    return sequence.at_image_scale(found)


def check_people(people: str, resume: bool) -> None:
    """Refuse a ``--people`` outside :data:`PEOPLE`, and ``--resume`` with ``all``."""
    if people not in PEOPLE:
        raise ValueError(f"--people must be one of {list(PEOPLE)}, got {people!r}")
    if people == "all" and resume:
        raise ValueError("--resume continues one person's run; --people all keeps no checkpoint")


def _person_config(config: TrackConfig) -> TrackConfig:
    """The configuration of each person's run: its own automatic start."""
    if config.init == "groundtruth":
        raise ValueError("--people all starts every person from their own keypoints: "
                         "--init groundtruth is for one person")
    return dataclasses.replace(config, init="auto")


def _frames_of(person: PersonTrack, keypoints: Keypoints2D, sequence, selected: range,
               config: TrackConfig) -> tuple[range | None, str]:
    """The frames to track a person over, from its first frame that triangulates the trunk."""
    inside = [t for t in selected if person.first_frame <= t <= person.last_frame]
    if len(inside) < 2:
        return None, "fewer than two of the frames asked for"
    subject = subject_keypoints(keypoints, sequence.cameras, inside,
                                config.keypoints.min_confidence)
    row = first_rooted(subject.joints)
    if row is None or len(inside) - row < 2:
        return None, "the keypoints never triangulate the pelvis, hips and thorax"
    return range(inside[row], inside[-1] + 1, selected.step), ""


def track_people(sequence, config: TrackConfig, selected: range,
                 given: Keypoints2D | None = None, progress: bool = False) -> PeopleResult:
    """Detect, associate and track every person of a sequence (see the module docstring).

    Raises
    ------
    ValueError
        ``--init groundtruth``, no detector and no keypoints given, or nobody found.
    """
    person_config = _person_config(config)
    keypoints = people_keypoints(sequence, given, progress, selected)
    association = associate(keypoints, sequence.cameras)
    if not association.people:
        config_views = association.config
        raise ValueError(f"{sequence.path}: nobody was seen in {config_views.start_views} views "
                         f"(or all, with fewer cameras) in {config_views.confirm_frames} "
                         "consecutive frames: nobody to track")
    runs, notes = [], []
    start = time.perf_counter()
    for person in association.people:
        own = person_keypoints(keypoints, person)
        frames, why = _frames_of(person, own, sequence, selected, person_config)
        if frames is None:
            runs.append(None)
            notes.append(f"person {person.id} not tracked: {why}")
            continue
        runs.append(track(sequence, person_config, frames, progress=progress, keypoints=own))
    for person in association.pending:
        notes.append(f"someone was seen from frame {person.first_frame} on, in fewer than "
                     f"{association.config.confirm_frames} frames before the end: not tracked")
    unexplained = [t for t in association.unexplained if t in selected]  # the run's frames
    if unexplained:
        notes.append(f"in {len(unexplained)} frames a detection was explained by "
                     f"no person (found in {association.config.start_views} views, followed in "
                     "two): someone seen by one camera only, a person's detection where a nearer "
                     "one hides it, or a false detection; not tracked")
    return PeopleResult(np.array(list(selected)), association.people, runs, notes, association,
                        time.perf_counter() - start)


def _person_entry(person: PersonTrack, run: TrackResult | None, frames: np.ndarray) -> dict:
    """A person of ``report.json``: where it is seen among the run's ``frames``, and its run."""
    seen = sorted(t for t in person.detections if frames[0] <= t <= frames[-1])
    entry = {"id": person.id, "first_frame": int(seen[0]) if seen else None,
             "last_frame": int(seen[-1]) if seen else None, "detected_frames": len(seen)}
    if run is not None:
        entry.update({"folder": f"person_{person.id}",
                      "tracked_frames": [int(run.frames[0]), int(run.frames[-1])],
                      "seconds_per_frame": float(np.mean(run.seconds_per_frame)),
                      "lost_frames": [int(f) for f in run.recovered_frames],
                      "limb_restarted_frames": [int(f) for f in run.limb_restarted_frames]})
    return entry


def write_people(out: Path, sequence, config: TrackConfig, result: PeopleResult,
                 figures: bool) -> dict:
    """The output folder of a run of several people (see the module docstring) into ``out``."""
    tracked = [(p, r) for p, r in zip(result.people, result.runs, strict=True) if r is not None]
    person_config = _person_config(config)
    for person, run in tracked:
        (out / f"person_{person.id}").mkdir()
        write_files(out / f"person_{person.id}", sequence, person_config, run, figures)
    ids = np.array([p.id for p in result.people], dtype=np.int64)
    np.savez(out / "joints.npz", joints=result.joints, frames=result.frames, person_ids=ids,
             joint_names=np.array(JOINT_NAMES))
    save_config(config, out / "config.toml")
    if figures:
        save_people_overlays(sequence, result.joints, result.frames, ids, out / "overlays")
    tracked_frames = sum(len(r.frames) - 1 for _, r in tracked)
    report = {
        "method": config.method, **sequence_fields(sequence, out), "people_mode": "all",
        "configuration": to_dict(config), "frames": [int(t) for t in result.frames],
        "sequence_frames": int(sequence.n_frames), "cameras": sequence.camera_names,
        "calibration_sha256": calibration_digest(sequence.path),
        "people": [_person_entry(p, r, result.frames)
                   for p, r in zip(result.people, result.runs, strict=True)],
        "notes": result.notes,
        # as one run's: the filters' seconds per tracked frame (start and refinement apart),
        # all people together; the wall time of the runs (starts and refinements included)
        "seconds_per_frame": float(sum(np.sum(r.seconds_per_frame) for _, r in tracked)
                                   / max(len(result.frames) - 1, 1)),
        "seconds_per_person_frame": float(sum(np.sum(r.seconds_per_frame) for _, r in tracked)
                                          / max(tracked_frames, 1)),
        "seconds_wall": result.seconds,
        "likelihood_evaluations_per_frame": float(sum(
            np.sum(r.evaluations_per_frame) for _, r in tracked) / max(len(result.frames) - 1, 1)),
    }
    truth_path = sequence.path / PEOPLE_TRUTH_FILE
    if truth_path.is_file():
        report["scores"] = score_people(result.joints, result.frames, ids,
                                        PeopleTruth.load(truth_path))
    elif sequence.groundtruth is not None:
        one = sequence.groundtruth
        report["scores"] = score_people(result.joints, result.frames, ids,
                                        PeopleTruth(one.joints[None], valid=one.valid[None]))
    report["status"] = "complete"
    (out / "report.json").write_text(json.dumps(report, indent=2))
    return report
