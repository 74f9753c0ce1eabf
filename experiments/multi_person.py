"""Several people: identities, per-person errors against each person tracked alone, speed.

    python experiments/multi_person.py [--out runs/multi_person] [--frames 40]
        [--detectors simulated blazepose] [--scenes two_a two_b three two_c three_b]
        [--no-ghosts]

Renders scenes of two and three people whose paths cross (CMU walks of different subjects from
``../shared/data/mocap/cmu-walks``, :mod:`eetrack.synthetic.crowd`, four cameras), and each
person of each scene alone (the same room, looks, cameras and frames). Every run is
:func:`eetrack.pipeline.run_sequence` with the tracking defaults and ``init = "auto"``; the truth
is used only for the scores. Per detector:

- ``simulated``: the true joints projected with 1.5 px noise, occluded joints removed
  (:mod:`eetrack.synthetic.detections`), given as ``--keypoints`` (the path of a user's
  OpenPose / Pose2Sim JSON with ``people[]``);
- ``blazepose``: nothing given, the built-in detector (per person's region,
  :mod:`eetrack.observation.keypoints.people_detector`; alone: the one-person detector).

Prints one row per scene, detector and person: the people found, the truth person matched,
frames with the identity of another person, the mean joint error of ``--people all`` and of the
person's single-person run over the same frames, and their difference; then seconds per frame
against the number of people (the filters' seconds per tracked frame as a run's report gives
them, and the wall time of the whole run per frame, detection included) and ``--people all``
on the first person's single-person sequence (people found). A person's single-person run is
reused from an earlier call (``OUT/<scene>/runs_<detector>/alone_<p>``; delete it to time it
again). The association was tuned on CMU 002_01, 005_01 and 007_03 with seed 5, and on scene
two_a's first 20 frames; the built-in detector's region rules on scenes two_a, two_b and three;
scenes two_c and three_b were held out of both.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from eetrack.datasets.people_truth import PEOPLE_TRUTH_FILE, PeopleTruth
from eetrack.inference.tracker import TrackConfig
from eetrack.io.keypoints import save_keypoints
from eetrack.mocap.joints import load_mocap
from eetrack.pipeline.run import run_sequence
from eetrack.synthetic.crowd import crossing_walks, synthesize_people
from eetrack.synthetic.detections import simulated_people_keypoints
from eetrack.synthetic.sequences import centre_walk, default_cameras

MOCAP = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap" / "cmu-walks"
FPS = 60.0
#: name -> (clips, seed); the built-in detector's region rules were tuned on the first three,
#: the last two were held out
SCENES = {
    "two_a": (("002_02.bvh", "007_01.bvh"), 301),
    "two_b": (("005_01.bvh", "007_05.bvh"), 302),
    "three": (("002_02.bvh", "007_06.bvh", "005_01.bvh"), 303),
    "two_c": (("007_04.bvh", "002_01.bvh"), 311),
    "three_b": (("005_01.bvh", "002_01.bvh", "007_08.bvh"), 313),
}


def render(out: Path, name: str, frames: int) -> tuple[Path, list[Path]]:
    """The scene and each of its people alone (rendered once)."""
    clips, seed = SCENES[name]
    walks = [centre_walk(load_mocap(MOCAP / c, fps=FPS, floor=True).joints, FPS) for c in clips]
    people = crossing_walks(walks, frames)
    cameras = default_cameras(4)
    scene = out / name / "scene"
    alone = [out / name / f"alone_{p}" for p in range(len(clips))]
    if not (scene / PEOPLE_TRUTH_FILE).is_file():
        shutil.rmtree(out / name, ignore_errors=True)
        synthesize_people(scene, people, FPS, cameras, seed)
        for p, path in enumerate(alone):
            synthesize_people(path, people, FPS, cameras, seed, alone=p)
    return scene, alone


def _keypoints(path: Path, people: np.ndarray, seed: int) -> Path:
    """Simulated detections of ``people`` (P, T, 15, 3) in the sequence's cameras, saved."""
    cameras = default_cameras(4)
    file = path.parent / f"{path.name}_simulated.npz"
    if not file.is_file():
        save_keypoints(file, simulated_people_keypoints(people, cameras,
                                                        np.random.default_rng(seed)))
    return file


def _per_frame(report: dict) -> dict[int, float]:
    return {t: e for t, e in zip(report["evaluated_frames"], report["per_frame_error_mm"],
                                 strict=True) if e is not None}


def _alone(path: Path, config: TrackConfig, out: Path, keypoints: Path | None) -> dict:
    """A person's single-person run, reused from ``out`` when an earlier run completed it (its
    render and detections do not change with the multi-person code)."""
    if (out / "report.json").is_file():
        report = json.loads((out / "report.json").read_text())
        if report.get("status") == "complete":
            return report
    shutil.rmtree(out, ignore_errors=True)
    if keypoints is None:  # the one-person BlazePose, detected afresh
        for f in ("keypoints2d.npz", "masks.npz"):
            (path / f).unlink(missing_ok=True)
    start = time.perf_counter()
    report = run_sequence(path, config, out, keypoints=keypoints, progress=False, figures=False)
    # the whole run (detection, start, filter, refinement) per frame, kept with the report
    report["wall_seconds_per_frame"] = (time.perf_counter() - start) / len(report["frames"])
    (out / "report.json").write_text(json.dumps(report, indent=2))
    return report


def run_scene(out: Path, name: str, frames: int, detector: str, config: TrackConfig,
              ghosts: bool = True) -> dict:
    """The scene with ``--people all`` and each person alone; rows of the table."""
    scene, alone = render(out, name, frames)
    truth = PeopleTruth.load(scene / PEOPLE_TRUTH_FILE)
    seed = SCENES[name][1]
    runs = out / name / f"runs_{detector}"
    shutil.rmtree(runs / "all", ignore_errors=True)
    kp = None if detector == "blazepose" else _keypoints(scene, truth.joints, seed)
    if detector == "blazepose":  # detections of earlier runs are kept in the sequence folder
        (scene / "keypoints2d_people.npz").unlink(missing_ok=True)
    start = time.perf_counter()
    report = run_sequence(scene, config, runs / "all", keypoints=kp, people="all",
                          progress=False, figures=False)
    wall = (time.perf_counter() - start) / frames
    scores = {s["id"]: s for s in report["scores"]}
    rows, alone_seconds, single_people, alone_reports = [], [], [], []
    for p, path in enumerate(alone):
        kp_p = None if kp is None else _keypoints(path, truth.joints[p:p + 1], seed + 1 + p)
        single = _alone(path, config, runs / f"alone_{p}", kp_p)
        alone_seconds.append(single["seconds_per_frame"])
        alone_reports.append(single)
        if p == 0 and ghosts:  # --people all on a one-person sequence: exactly one person?
            (path / "keypoints2d_people.npz").unlink(missing_ok=True)
            shutil.rmtree(runs / f"alone_{p}_all", ignore_errors=True)
            again = run_sequence(path, config, runs / f"alone_{p}_all", keypoints=kp_p,
                                 people="all", progress=False, figures=False)
            single_people.append(len(again["people"]))
        match = [s for s in scores.values() if s["truth_id"] == int(truth.person_ids[p])]
        row = {"scene": name, "detector": detector, "person": p, "found": len(report["people"])}
        if match:
            own = _per_frame_all(runs / "all", match[0]["id"], truth, p)
            ref = _per_frame(single)
            common = sorted(set(ref) & set(own))
            row.update({"id": match[0]["id"], "switch_frames": match[0]["identity_switch_frames"],
                        "all_mm": float(np.mean([own[t] for t in common])) if common else None,
                        "alone_mm": float(np.mean([ref[t] for t in common])) if common else None,
                        "frames": len(common)})
        rows.append(row)
    return {"rows": rows, "seconds_all": report["seconds_per_frame"], "wall_all": wall,
            "wall_alone": [r.get("wall_seconds_per_frame") for r in alone_reports],
            "seconds_person": [p.get("seconds_per_frame") for p in report["people"]],
            "people": len(truth.person_ids), "seconds_alone": alone_seconds,
            "single_people": single_people}


def _per_frame_all(out: Path, person_id: int, truth: PeopleTruth, p: int) -> dict[int, float]:
    """Per tracked frame of a ``--people all`` person (its first left out), the mean joint
    error (mm) against true person ``p``."""
    arrays = np.load(out / "joints.npz")
    joints = arrays["joints"][list(arrays["person_ids"]).index(person_id)]
    rows = np.flatnonzero(np.isfinite(joints).all(axis=(1, 2)))[1:]
    frames = arrays["frames"][rows]
    errors = np.linalg.norm(joints[rows] - truth.joints[p, frames], axis=-1).mean(axis=-1)
    return {int(t): float(e) * 1000 for t, e in zip(frames, errors, strict=True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/multi_person"))
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--detectors", nargs="+", default=["simulated", "blazepose"])
    parser.add_argument("--scenes", nargs="+", default=list(SCENES))
    parser.add_argument("--no-ghosts", action="store_true",
                        help="skip --people all on the first person's one-person render")
    args = parser.parse_args()
    config = TrackConfig(init="auto")
    results = [run_scene(args.out, name, args.frames, detector, config, not args.no_ghosts)
               for detector in args.detectors for name in args.scenes]
    print("| scene | detector | person | people found | id | identity-switch frames | "
          "error, --people all (mm) | error, alone (mm) | difference (mm) | frames |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for result in results:
        for r in result["rows"]:
            if r.get("all_mm") is None:
                print(f"| {r['scene']} | {r['detector']} | {r['person']} | {r['found']} | "
                      "not tracked | | | | | |")
                continue
            print(f"| {r['scene']} | {r['detector']} | {r['person']} | {r['found']} | {r['id']} "
                  f"| {r['switch_frames']} | {r['all_mm']:.1f} | {r['alone_mm']:.1f} | "
                  f"{r['all_mm'] - r['alone_mm']:+.1f} | {r['frames']} |")
    print("\n| scene | detector | people | s/frame, --people all | s/frame of each person's run "
          "| s/frame of each person alone | wall s/frame, --people all | wall s/frame of each "
          "person alone | --people all on person 0 alone: people found |")
    print("|---|---|---|---|---|---|---|---|---|")
    for result in results:
        r = result["rows"][0]
        each = ", ".join(f"{s:.2f}" for s in result["seconds_person"] if s is not None)
        alone = ", ".join(f"{s:.2f}" for s in result["seconds_alone"])
        wall = ", ".join("-" if s is None else f"{s:.2f}" for s in result["wall_alone"])
        print(f"| {r['scene']} | {r['detector']} | {result['people']} | "
              f"{result['seconds_all']:.2f} | {each} | {alone} | {result['wall_all']:.2f} | "
              f"{wall} | {result['single_people']} |")


if __name__ == "__main__":
    main()
