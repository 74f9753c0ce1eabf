"""eetrack against Pose2Sim 0.10.49 on the same 2D keypoints, scored against the ground truth.

    NUMBA_NUM_THREADS=1 python benchmarks/compare_pose2sim.py [--out runs/compare_pose2sim]
        [--set tuning|heldout|final|fresh|yule|styles|runs] [--sequences NAME ...] [--frames 50]
        [--size 640x480] [--check] [--real] [--pose2sim-env runs/pose2sim_env]
        [--undistort auto|yes|no]

For every sequence of the set (``--set``: ``tuning``, the six of :data:`SEQUENCES` that eetrack's
defaults were chosen on; ``heldout``, the six of :data:`HELDOUT`, other clips, bodies, rooms and
seeds of the same kinds, which the mirrored-view step of
:mod:`eetrack.observation.keypoints.mirror` was checked on while it was developed; ``final``,
six more of :data:`FINAL`, looked at only once a default was fixed; ``fresh``, six of
:data:`FRESH` made after the last choice of a default; ``yule``, six of :data:`YULE` made
later still, three of them with two cameras; ``styles``, six of :data:`STYLED`, procedural
gaits in the styles of :data:`eetrack.synthetic.gait.STYLES` (stooped, brisk); ``runs``, six
of :data:`RUNS`, procedural runs (the ``run`` style); rendered once
by eetrack's renderer from the shared CMU mocap, ``../shared/data/mocap/cmu-walks``, or a
procedural gait;
the body, clothing and room vary with the seed; 2, 3 or 4 cameras; lens distortion or not):

1. the default detector runs once (``eetrack detect``: BlazePose, ``SEQ/keypoints2d.npz``);
2. ``eetrack track SEQ --out OUT --init auto --no-figures`` runs with the defaults (the ground
   truth is not used to start; ``--no-figures`` changes no result);
3. eetrack's own triangulation of the keypoints
   (:func:`eetrack.observation.keypoints.people.triangulate_sequence`);
4. Pose2Sim's ``triangulation()`` and ``filtering()`` run on the same keypoints, written as a
   Pose2Sim project (:mod:`pose2sim_project`: OpenPose JSON, Calib.toml, Config.toml) in a
   virtual environment the script creates once (``--pose2sim-env``; ``pip install
   pose2sim==0.10.49``). Its triangulated TRC before filtering is scored too.

Pose2Sim's ``undistort_points`` is off in its defaults (and its demo Config.toml puts the key
where triangulation does not read it); ``--undistort auto`` (default) turns it on where the
calibration has lens distortion, as a careful user would: without it the ``--check`` of a
distorted rig is 16 mm off (45 mm at worst) instead of 0.

With ``--real`` the shared Pose2Sim trial (``../shared/data/pose2sim-balancing``) is added, with
its own OpenPose BODY_25B JSON as the keypoints: imported by ``eetrack import pose2sim`` (half
resolution, ``--stature 1.72``), tracked on its first ``--frames`` frames, and Pose2Sim rerun on
the JSON (``personAssociation()`` first: bystanders are detected in two views; without
``undistort_points``, which that step of 0.10.49 cannot run with, and without which the
reference was made). There is no motion capture: every system is scored against the trial's
published Pose2Sim result; the row is left out of the means and the ratios.

Renders, detections and eetrack runs are cached under ``--out`` (delete a folder to redo it);
Pose2Sim and the scores are redone on every call. Seconds per frame are wall clock on whatever
the machine is doing at the time (one thread for eetrack with ``NUMBA_NUM_THREADS=1``).

``groundtruth.npz`` serves only the scores. Scored: frames 1 .. T-1 (frame 0 is eetrack's start)
and the 14 joints that every system gives (BlazePose has no head top, so the triangulations have
no head; eetrack's 15-joint error is printed beside). The primary systems (``eetrack track`` and
Pose2Sim filtered) are scored on the same frames: those where both give all 14 joints; frames
where one gives nothing are counted (``missing``), never dropped silently (Pose2Sim's
``filtering()`` drops the last frame; its triangulation may trim the start). The two auxiliary
triangulations are scored on those frames where they give all 14 joints (``covered``).

Per sequence and system: the mean joint error (MPJPE, mm), the worst frame, per-joint errors,
the error with the system's own mean per-joint offset removed (keypoint definitions are not
joint centres), frames over 100 mm, frames whose left/right labels are mirrored against the
truth, the mean absolute error of the flexion angles of knees, hips and elbows (3D angles
between segments: knee thigh-shank, elbow upper arm-forearm, hip trunk-thigh with the trunk
from mid-hips to mid-shoulders, so that every system uses the same points; degrees) and seconds
per frame (eetrack: ``report.json`` with the first frame, numba's compilation, excluded, raw in
brackets; Pose2Sim: its two calls, imports excluded). Then the mean over the sequences and the
ratio eetrack / Pose2Sim. Writes ``OUT/compare_pose2sim.md`` and ``OUT/compare_pose2sim.json``.

``--check`` replaces the detections by the exact projections of the ground-truth joints (the 12
limb keypoints, confidence 1, the others absent) and verifies that every conversion (JSON,
Calib.toml, TRC names, axes and frames) returns them: Pose2Sim's triangulation and eetrack's
must come back at ~0 mm on the 12 limb joints, and on the pelvis and thorax measured against the
keypoints' definition (the mean of the hips, of the shoulders); against the ground-truth pelvis
and thorax the difference is the definition offset. eetrack's tracker is not run in this mode.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pose2sim_project as p2s
from eetrack.datasets.pose2sim import import_pose2sim, joints_from_trc
from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.keypoints import KEYPOINTS_FILE, Keypoints2D, load_keypoints, to_joints15
from eetrack.io.sequence import SequenceFolder
from eetrack.observation.keypoints.detectors import detect_and_save
from eetrack.observation.keypoints.people import triangulate_sequence
from eetrack.synthetic.gait import STYLES
from eetrack.synthetic.sequences import synthesize_once

ROOT = Path(__file__).resolve().parents[1]
MOCAP = ROOT / ".." / "shared" / "data" / "mocap" / "cmu-walks"
DATA = ROOT / ".." / "shared" / "data" / "pose2sim-balancing"
#: name -> (BVH file, or None for a procedural walk, or a procedural gait style of
#: :data:`eetrack.synthetic.gait.STYLES`; cameras, seed, lens distortion)
SEQUENCES = {
    "cmu02_3cams": ("002_01.bvh", 3, 21, False),
    "cmu07_2cams": ("007_03.bvh", 2, 22, False),
    "cmu05_4cams_distorted": ("005_01.bvh", 4, 23, True),
    "procedural_3cams": (None, 3, 24, False),
    "cmu07_3cams_distorted": ("007_08.bvh", 3, 25, True),
    "procedural_4cams": (None, 4, 26, False),
}
#: the same kinds of sequence with other clips, bodies, rooms and seeds, kept apart from every
#: choice of eetrack's defaults (``--set heldout``): what the defaults were tuned on is the set
#: above (``--set tuning``)
HELDOUT = {
    "ho_cmu02b_3cams": ("002_02.bvh", 3, 41, False),
    "ho_cmu07a_4cams_distorted": ("007_01.bvh", 4, 42, True),
    "ho_cmu05_2cams": ("005_01.bvh", 2, 43, False),
    "ho_cmu07e_3cams": ("007_05.bvh", 3, 44, False),
    "ho_procedural_3cams_distorted": (None, 3, 45, True),
    "ho_cmu07g_4cams": ("007_07.bvh", 4, 46, False),
}
#: a third set, never looked at while a default was chosen (``--set final``)
FINAL = {
    "fi_cmu07b_3cams": ("007_02.bvh", 3, 61, False),
    "fi_cmu07c_4cams": ("007_04.bvh", 4, 62, False),
    "fi_cmu02a_2cams": ("002_01.bvh", 2, 63, True),
    "fi_cmu07f_3cams_distorted": ("007_06.bvh", 3, 64, True),
    "fi_procedural_4cams": (None, 4, 65, False),
    "fi_cmu05_3cams": ("005_01.bvh", 3, 66, False),
}
#: a fourth set, made after the mirrored-view step's jump cost was chosen (``--set fresh``)
FRESH = {
    "fr_cmu02b_4cams_distorted": ("002_02.bvh", 4, 81, True),
    "fr_cmu07h_2cams": ("007_08.bvh", 2, 82, False),
    "fr_cmu07c_3cams_distorted": ("007_03.bvh", 3, 83, True),
    "fr_procedural_2cams": (None, 2, 84, False),
    "fr_cmu05_4cams": ("005_01.bvh", 4, 85, False),
    "fr_cmu07f_3cams": ("007_06.bvh", 3, 86, False),
}
#: a fifth set, made on 2026-12-25 with the defaults of the fourth unchanged (``--set yule``;
#: three of its six walks have two cameras)
YULE = {
    "yu_cmu07d_2cams": ("007_04.bvh", 2, 101, False),
    "yu_cmu02b_2cams_distorted": ("002_02.bvh", 2, 102, True),
    "yu_procedural_2cams": (None, 2, 103, False),
    "yu_cmu07g_3cams": ("007_07.bvh", 3, 104, False),
    "yu_cmu07a_4cams": ("007_01.bvh", 4, 105, False),
    "yu_cmu05_3cams_distorted": ("005_01.bvh", 3, 106, True),
}
#: a sixth set, of motion no earlier set has: procedural gaits in the styles of
#: :data:`eetrack.synthetic.gait.STYLES` (``--set styles``, made on 2026-12-25)
STYLED = {
    "st_stooped_3cams": ("stooped", 3, 121, False),
    "st_stooped_4cams_distorted": ("stooped", 4, 122, True),
    "st_brisk_3cams": ("brisk", 3, 123, False),
    "st_brisk_4cams": ("brisk", 4, 124, False),
    "st_stooped_2cams": ("stooped", 2, 125, False),
    "st_brisk_2cams_distorted": ("brisk", 2, 126, True),
}
#: a seventh set, of the ``run`` style (a jog: fast limbs, the pelvis bouncing; ``--set runs``,
#: made on 2026-12-25 after the styles set, before any default was changed on it)
RUNS = {
    "ru_run_3cams": ("run", 3, 141, False),
    "ru_run_4cams_distorted": ("run", 4, 142, True),
    "ru_run_4cams": ("run", 4, 143, False),
    "ru_run_3cams_distorted": ("run", 3, 144, True),
    "ru_run_2cams": ("run", 2, 145, False),
    "ru_run_3cams_b": ("run", 3, 146, False),
}
SETS = {"tuning": tuple(SEQUENCES), "heldout": tuple(HELDOUT), "final": tuple(FINAL),
        "fresh": tuple(FRESH), "yule": tuple(YULE), "styles": tuple(STYLED),
        "runs": tuple(RUNS)}
SEQUENCES.update(HELDOUT)
SEQUENCES.update(FINAL)
SEQUENCES.update(FRESH)
SEQUENCES.update(YULE)
SEQUENCES.update(STYLED)
SEQUENCES.update(RUNS)
J = {name: j for j, name in enumerate(JOINT_NAMES)}
#: the joints every system gives from BlazePose keypoints
SCORED = tuple(j for j, name in enumerate(JOINT_NAMES) if name != "head")
LIMB_JOINTS = tuple(j for j, name in enumerate(JOINT_NAMES) if name[:2] in ("l_", "r_"))
SWAP = np.array([J[n.replace("l_", "#").replace("r_", "l_").replace("#", "r_")]
                 for n in JOINT_NAMES])
#: the columns of the table: eetrack, its triangulation, Pose2Sim filtered, Pose2Sim unfiltered
SYSTEMS = {
    "eetrack": "`eetrack track` defaults",
    "eetrack_tri": "eetrack's triangulation",
    "pose2sim": "Pose2Sim triangulation + filtering",
    "pose2sim_tri": "Pose2Sim triangulation only",
}
PRIMARY = ("eetrack", "pose2sim")
OVER_MM = 100.0


# ------------------------------------------------------------------------------------ scores
def _angle(a, b, c) -> np.ndarray:
    """Angle at b between b->a and b->c, degrees (..., 3) -> (...)."""
    u, v = a - b, c - b
    with np.errstate(invalid="ignore", divide="ignore"):  # NaN for a zero-length segment
        cos = (u * v).sum(-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def flexion_angles(joints: np.ndarray) -> dict[str, np.ndarray]:
    """Flexion of knees, hips and elbows, degrees, 0 = straight; each (T, 2) left, right."""
    mid_hip = joints[:, [J["l_hip"], J["r_hip"]]].mean(axis=1)
    mid_shoulder = joints[:, [J["l_shoulder"], J["r_shoulder"]]].mean(axis=1)
    out = {"knee": [], "hip": [], "elbow": []}
    for s in ("l_", "r_"):
        hip, knee, ankle = (joints[:, J[s + p]] for p in ("hip", "knee", "ankle"))
        shoulder, elbow, wrist = (joints[:, J[s + p]] for p in ("shoulder", "elbow", "wrist"))
        out["knee"].append(180.0 - _angle(hip, knee, ankle))
        out["elbow"].append(180.0 - _angle(shoulder, elbow, wrist))
        # the angle between the trunk (down) and the thigh: hip + (mid_shoulder - mid_hip) is up
        out["hip"].append(180.0 - _angle(hip + (mid_shoulder - mid_hip), hip, knee))
    return {k: np.stack(v, axis=1) for k, v in out.items()}


def score(joints: np.ndarray, truth: np.ndarray, frames: np.ndarray) -> dict:
    """The scores of one system on ``frames`` (rows of ``joints`` and ``truth``), mm and deg."""
    if frames.size == 0:
        return {"frames": 0}
    est, ref = joints[frames], truth[frames]
    err = np.linalg.norm(est - ref, axis=-1) * 1000.0  # (F, 15)
    scored = err[:, SCORED]
    per_frame = scored.mean(axis=1)
    with warnings.catch_warnings():  # the head of the triangulations: all NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        offset = np.nanmean(est - ref, axis=0)  # (15, 3): the system's mean per-joint offset
    centred = np.linalg.norm(est - offset - ref, axis=-1)[:, SCORED] * 1000.0
    swapped = np.linalg.norm(est[:, SWAP] - ref, axis=-1)[:, SCORED].mean(axis=1) * 1000.0
    angles, true_angles = flexion_angles(est), flexion_angles(ref)
    worst = int(np.argmax(per_frame))
    out = {
        "frames": int(frames.size),
        "mpjpe_mm": float(scored.mean()),
        "mpjpe15_mm": float(err.mean()) if np.isfinite(err).all() else None,
        "worst_frame_mm": float(per_frame[worst]),
        "worst_frame": int(frames[worst]),
        "per_joint_mm": {JOINT_NAMES[j]: float(np.mean(err[:, j])) if np.isfinite(err[:, j]).all()
                         else None for j in range(len(JOINT_NAMES))},
        "offset_removed_mm": float(centred.mean()),
        "over_100mm": int((per_frame > OVER_MM).sum()),
        "mirrored": int((swapped < per_frame).sum()),
        # NaN where a system puts two joints of a limb on the same point: not counted
        "flexion_error_deg": {k: float(np.nanmean(np.abs(angles[k] - true_angles[k])))
                              for k in angles},
    }
    return out


def complete(joints: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Those ``frames`` where all the scored joints are finite."""
    return frames[np.isfinite(joints[frames][:, SCORED]).all(axis=(1, 2))]


# ------------------------------------------------------------------------------------ runs
@dataclass
class SequenceRun:
    """Everything measured on one sequence."""

    name: str
    n_frames: int
    n_cameras: int
    distortion: bool
    joints: dict[str, np.ndarray] = field(default_factory=dict)
    seconds_per_frame: dict[str, float] = field(default_factory=dict)
    notes: dict = field(default_factory=dict)
    scores: dict = field(default_factory=dict)
    missing: dict = field(default_factory=dict)
    #: scored against a markerless reference, not motion capture: left out of the means
    real: bool = False


def render(folder: Path, name: str, frames: int, size: tuple[int, int]) -> Path:
    """The sequence ``name`` of :data:`SEQUENCES`, rendered once into ``folder``."""
    motion, cameras, seed, distortion = SEQUENCES[name]
    options = {"n_frames": frames, "n_cameras": cameras, "seed": seed, "distortion": distortion,
               "size": size}
    if motion is None or motion in STYLES:
        return synthesize_once(folder, None, style=motion or "walk", **options)
    return synthesize_once(folder, MOCAP / motion, **options)


def detections(seq: SequenceFolder) -> tuple[np.ndarray, np.ndarray, float]:
    """The sequence's BlazePose keypoints (detected once), the most confident person per view.

    Returns
    -------
    xy (T, C, 1, 33, 2), confidence (T, C, 1, 33), seconds per frame of the detection (0 when
    they were already there)
    """
    start = time.perf_counter()
    if (seq.path / KEYPOINTS_FILE).is_file():
        keypoints, seconds = seq.keypoints, 0.0
    else:
        keypoints = detect_and_save(seq, progress=False)
        seconds = (time.perf_counter() - start) / seq.n_frames
    if keypoints.layout != p2s.LAYOUT:
        raise SystemExit(f"{seq.path}: keypoints of layout {keypoints.layout}, not {p2s.LAYOUT}")
    keypoints = keypoints.most_confident_person()
    return keypoints.xy, keypoints.confidence, seconds


def truth_keypoints(seq: SequenceFolder) -> tuple[np.ndarray, np.ndarray]:
    """The exact projections of the ground truth as BlazePose keypoints (``--check``).

    The 12 limb joints give the keypoints of the same name; every other keypoint is absent.
    """
    names = LAYOUTS[p2s.LAYOUT]
    truth = seq.groundtruth.joints
    T, C = truth.shape[0], len(seq.cameras)
    xy = np.full((T, C, 1, len(names), 2), np.nan)
    confidence = np.zeros((T, C, 1, len(names)))
    for j in LIMB_JOINTS:
        joint = JOINT_NAMES[j]
        k = names.index(("left_" if joint[0] == "l" else "right_") + joint[2:])
        for c, cam in enumerate(seq.cameras):
            xy[:, c, 0, k] = cam.project(truth[:, j])
            confidence[:, c, 0, k] = 1.0
    return xy, confidence


#: options added to every ``eetrack track`` (``--track-args``: an ablation, never the defaults)
TRACK_ARGS: list[str] = []


def eetrack_command(seq: Path, out: Path, frames: int | None = None) -> list[str]:
    runner = "import sys; from eetrack.cli import main; sys.argv[0] = 'eetrack'; sys.exit(main())"
    return [sys.executable, "-c", runner, "track", str(seq), "--out", str(out), "--init", "auto",
            "--no-figures", "--overwrite", *(["--frames", f"0:{frames}"] if frames else []),
            *TRACK_ARGS]


def run_eetrack(seq: Path, out: Path, n_frames: int,
                frames: int | None = None) -> tuple[np.ndarray, float | None, dict]:
    """``eetrack track SEQ --out OUT --init auto`` (defaults): joints per sequence frame.

    A run that fails gives NaN joints (every frame missing) and its error in the notes.
    """
    joints = np.full((n_frames, len(JOINT_NAMES), 3), np.nan)
    log = out.with_name(out.name + ".log")
    if not (out / "report.json").is_file():
        with log.open("w") as stream:
            done = subprocess.run(eetrack_command(seq, out, frames), stdout=stream,
                                  stderr=subprocess.STDOUT)
        if done.returncode != 0:
            lines = log.read_text(errors="replace").replace("\r", "\n").splitlines()
            error = next((ln for ln in reversed(lines) if "error" in ln.lower()), lines[-1:])
            print(f"eetrack track failed on {seq}: {error}", flush=True)
            return joints, None, {"failed": str(error), "log": str(log)}
    report = json.loads((out / "report.json").read_text())
    with np.load(out / "joints.npz") as data:
        tracked, frames = data["joints"], data["frames"]
    joints[frames] = tracked
    n = len(report["frames"]) - 1  # the tracked frames, the start excluded
    raw = float(report["seconds_per_frame"])
    after_first = (raw * n - float(report["seconds_first_frame"])) / max(n - 1, 1)
    notes = {"lost_frames": len(report.get("lost_frames", [])), "seconds_per_frame_raw": raw,
             "method": report.get("method"), "particles": report.get("particles"),
             "mean_error_mm_report": report.get("mean_error_mm")}
    return joints, after_first, notes


def run_sequence(name: str, folder: Path, out: Path, python: Path, check: bool,
                 undistort: str) -> SequenceRun:
    """All the systems on one sequence (or the conversion check), joints per sequence frame."""
    seq = SequenceFolder.open(folder)
    T = seq.n_frames
    distortion = any(np.any(c.dist != 0) for c in seq.cameras)
    run = SequenceRun(name, T, len(seq.cameras), distortion)
    if check:
        xy, confidence = truth_keypoints(seq)
        run.notes["keypoints"] = "ground-truth projections (--check)"
    else:
        xy, confidence, detect_s = detections(seq)
        run.notes["keypoints"] = "BlazePose (eetrack detect)"
        run.notes["detect_seconds_per_frame"] = detect_s
    run.notes["detected_views"] = float((confidence.max(axis=-1) > 0).mean())
    # eetrack's triangulation of the same keypoints
    start = time.perf_counter()
    xy15, conf15 = to_joints15_arrays(xy, confidence)
    tri = triangulate_sequence(xy15, conf15, seq.cameras)
    run.seconds_per_frame["eetrack_tri"] = (time.perf_counter() - start) / T
    run.joints["eetrack_tri"] = tri.joints
    # Pose2Sim on the same keypoints
    project = p2s.write_project(out / "pose2sim_project" / "trial", seq.cameras, xy, confidence)
    undistort_points = distortion if undistort == "auto" else undistort == "yes"
    info = p2s.run_pose2sim(python, project, seq.fps, undistort_points)
    raw_trc, filt_trc = p2s.result_files(project)
    run.joints["pose2sim_tri"] = p2s.trc_joints(raw_trc, info["skeleton_ids"], seq.fps, T)
    run.joints["pose2sim"] = p2s.trc_joints(filt_trc, info["skeleton_ids"], seq.fps, T)
    run.seconds_per_frame["pose2sim"] = sum(info["seconds"].values()) / T
    run.seconds_per_frame["pose2sim_tri"] = info["seconds"]["triangulation"] / T
    run.notes["pose2sim"] = {"version": info["version"], "undistort_points": undistort_points,
                             "trc": [raw_trc.name, filt_trc.name],
                             "frame_rate": info["config"]["project"]["frame_rate"],
                             "seconds": info["seconds"], "wall_seconds": info["wall_seconds"],
                             "lr_swap_skipped": "No left/right swap was performed"
                             in Path(info["log"]).read_text(errors="replace")}
    if not check:
        joints, sec, notes = run_eetrack(folder, out / "eetrack", T)
        run.joints["eetrack"] = joints
        if sec is not None:
            run.seconds_per_frame["eetrack"] = sec
        run.notes["eetrack"] = notes
    truth = seq.groundtruth.joints
    run.notes["detector_mirrored_views"] = mirrored_views(xy15[:, :, 0], truth, seq.cameras)
    seq.close()
    evaluate(run, truth, check)
    return run


def mirrored_views(xy15: np.ndarray, truth: np.ndarray, cameras) -> dict:
    """Per camera, the frames whose 2D limb joints fit the truth better with left and right swapped.

    ``xy15`` (T, C, 15, 2): the detections as joints; the truth is projected into every view.
    """
    limbs = list(LIMB_JOINTS)
    out = {}
    for c, cam in enumerate(cameras):
        proj = cam.project(truth)  # (T, 15, 2)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            given = np.nanmean(np.linalg.norm(xy15[:, c] - proj, axis=-1)[:, limbs], axis=1)
            swapped = np.nanmean(np.linalg.norm(xy15[:, c][:, SWAP] - proj, axis=-1)[:, limbs],
                                 axis=1)
        out[p2s.camera_folder_names(len(cameras))[c]] = int((swapped < given).sum())
    return out


def to_joints15_arrays(xy: np.ndarray, confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`eetrack.io.keypoints.to_joints15` of bare BlazePose arrays."""
    names = LAYOUTS[p2s.LAYOUT]
    keypoints = Keypoints2D(xy, confidence, p2s.LAYOUT, names,
                            tuple(p2s.camera_folder_names(xy.shape[1])), "benchmark")
    return to_joints15(keypoints)


def evaluate(run: SequenceRun, truth: np.ndarray, check: bool) -> None:
    """Scores of every system of ``run`` (module docstring: which frames)."""
    frames = np.arange(1, run.n_frames)
    # a primary system that gives nothing at all (a failed run) does not empty the others
    primary = [s for s in PRIMARY if s in run.joints and complete(run.joints[s], frames).size]
    common = frames
    for system in primary:
        common = np.intersect1d(common, complete(run.joints[system], frames))
    run.notes["scored_frames"] = [int(common.min()), int(common.max()), int(common.size)] \
        if common.size else []
    for system, joints in run.joints.items():
        own = complete(joints, frames)
        run.missing[system] = [int(t) for t in np.setdiff1d(frames, own)]
        used = common if system in primary else np.intersect1d(common, own)
        run.scores[system] = score(joints, truth, used)
        if not used.size:  # no frame with every joint: each joint on the frames that give it
            err = np.linalg.norm(joints[frames] - truth[frames], axis=-1) * 1000.0
            given = np.isfinite(err)
            run.scores[system]["partial_per_joint_mm"] = {
                JOINT_NAMES[j]: [float(err[given[:, j], j].mean()), int(given[:, j].sum())]
                if given[:, j].any() else None for j in range(len(JOINT_NAMES))}
    if check:
        # the pelvis and thorax of BlazePose are the means of the hips and of the shoulders
        defined = truth.copy()
        defined[:, J["pelvis"]] = truth[:, [J["l_hip"], J["r_hip"]]].mean(axis=1)
        defined[:, J["thorax"]] = truth[:, [J["l_shoulder"], J["r_shoulder"]]].mean(axis=1)
        run.notes["check"] = {}
        for system, joints in run.joints.items():
            used = np.intersect1d(common, complete(joints, frames))
            err = np.linalg.norm(joints[used] - defined[used], axis=-1) * 1000.0
            run.notes["check"][system] = {
                "limb_max_mm": float(err[:, LIMB_JOINTS].max()) if used.size else None,
                "limb_mean_mm": float(err[:, LIMB_JOINTS].mean()) if used.size else None,
                "pelvis_thorax_max_mm": float(err[:, [J["pelvis"], J["thorax"]]].max())
                if used.size else None,
                "frames": int(used.size)}


def run_real(data: Path, out: Path, python: Path, frames: int, undistort: str) -> SequenceRun:
    """The shared Pose2Sim trial with its OpenPose BODY_25B JSON, against Pose2Sim's own result.

    There is no motion capture: the reference is the trial's published Pose2Sim result
    (``reference/*_filt_butterworth.trc``), made from the same JSON. The sequence is imported
    with ``eetrack import pose2sim`` at half resolution (``--stature 1.72``) and tracked on its
    first ``frames`` frames; Pose2Sim runs ``personAssociation()`` first (bystanders are
    detected in two views) at full resolution, as the reference was made.
    """
    seq_path = out / "sequence"
    if not (seq_path / "sequence.toml").is_file():
        links = out / "import_project"
        shutil.rmtree(links, ignore_errors=True)
        for sub in ("calibration", "videos", "pose"):
            (links / sub).mkdir(parents=True)
        (links / "calibration" / "Calib.qca.txt").symlink_to(
            (data / "calibration" / "Calib.qca.txt").resolve())
        for video in sorted((data / "videos").glob("*.mp4")):
            (links / "videos" / video.name).symlink_to(video.resolve())
        for folder in sorted((data / "reference" / "openpose-2d").iterdir()):
            (links / "pose" / folder.name).symlink_to(folder.resolve())
        shutil.rmtree(seq_path, ignore_errors=True)
        import_pose2sim(links, seq_path, link=True, image_scale=0.5, stature_m=1.72)
    seq = SequenceFolder.open(seq_path)
    T = seq.n_frames
    keypoints = load_keypoints(seq_path / KEYPOINTS_FILE)  # the JSON's full-resolution pixels
    cameras = [c.scaled(1.0 / seq.image_scale) for c in seq.cameras]
    run = SequenceRun("pose2sim_balancing (real)", min(T, frames), len(cameras), True,
                      real=True)
    run.notes["keypoints"] = f"the trial's OpenPose {keypoints.layout} JSON"
    run.notes["reference"] = ("Pose2Sim's published result (reference/*_filt_butterworth.trc), "
                              "not motion capture")
    reference, _ = joints_from_trc(next((data / "reference").glob("*filt*.trc")),
                                   keypoints.layout)
    start = time.perf_counter()
    xy15, conf15 = to_joints15(keypoints)
    run.joints["eetrack_tri"] = triangulate_sequence(xy15, conf15, cameras).joints
    run.seconds_per_frame["eetrack_tri"] = (time.perf_counter() - start) / T
    project = p2s.write_project(out / "pose2sim_project" / "trial", cameras, keypoints.xy,
                                keypoints.confidence)
    # Pose2Sim 0.10.49's personAssociation() fails with undistort_points (IndexError in its
    # reprojection), and the reference was made without: auto is off here
    undistort_points = undistort == "yes"
    info = p2s.run_pose2sim(python, project, seq.fps, undistort_points, keypoints.layout,
                            ("personAssociation", *p2s.STEPS))
    raw_trc, filt_trc = p2s.result_files(project)
    for system, trc in (("pose2sim_tri", raw_trc), ("pose2sim", filt_trc)):
        run.joints[system] = p2s.trc_joints(trc, info["skeleton_ids"], seq.fps, T,
                                            keypoints.layout)
    run.seconds_per_frame["pose2sim"] = sum(info["seconds"].values()) / T
    run.seconds_per_frame["pose2sim_tri"] = info["seconds"]["triangulation"] / T
    run.notes["pose2sim"] = {"version": info["version"], "undistort_points": undistort_points,
                             "seconds": info["seconds"], "trc": [raw_trc.name, filt_trc.name]}
    joints, sec, notes = run_eetrack(seq_path, out / "eetrack", T, run.n_frames)
    run.joints["eetrack"] = joints
    if sec is not None:
        run.seconds_per_frame["eetrack"] = sec
    run.notes["eetrack"] = notes
    run.notes["detector_mirrored_views"] = {}
    seq.close()
    n = run.n_frames
    run.joints = {k: v[:n] for k, v in run.joints.items()}
    evaluate(run, reference[:n], check=False)
    return run


# ------------------------------------------------------------------------------------ tables
def _f(value, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def sequence_table(run: SequenceRun) -> list[str]:
    lines = [f"### {run.name} ({run.n_cameras} cameras, {run.n_frames} frames"
             f"{', lens distortion' if run.distortion else ''}; {run.notes['keypoints']})", "",
             ("Frames per view whose 2D keypoints are left/right mirrored against the truth: "
              + ", ".join(f"{k} {v}" for k, v in run.notes["detector_mirrored_views"].items()))
             if run.notes.get("detector_mirrored_views")
             else "Scored against " + run.notes.get("reference", "the ground truth"),
             "",
             "| system | scored frames | missing frames | MPJPE 14 (mm) | 15 joints | worst frame "
             "(mm @ frame) | offset removed (mm) | frames > 100 mm | L/R mirrored frames | "
             "knee / hip / elbow flexion error (deg) | s/frame |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for system, label in SYSTEMS.items():
        if system not in run.scores:
            continue
        s = run.scores[system]
        if not s["frames"]:
            failed = run.notes.get(system, {}).get("failed") if system in PRIMARY else None
            label += f" (failed: {failed})" if failed else ""
            lines.append(f"| {label} | 0 | {len(run.missing[system])} | - | - | - | - | - | - | "
                         f"- | - |")
            continue
        flex = s["flexion_error_deg"]
        sec = run.seconds_per_frame.get(system)
        if system == "eetrack" and sec is not None:
            sec_text = f"{sec:.2f} ({run.notes['eetrack']['seconds_per_frame_raw']:.2f})"
        else:
            sec_text = _f(sec, 3)
        lines.append(
            f"| {label} | {s['frames']} | {len(run.missing[system])} | {s['mpjpe_mm']:.1f} | "
            f"{_f(s['mpjpe15_mm'])} | {s['worst_frame_mm']:.1f} @ {s['worst_frame']} | "
            f"{s['offset_removed_mm']:.1f} | {s['over_100mm']} | {s['mirrored']} | "
            f"{flex['knee']:.1f} / {flex['hip']:.1f} / {flex['elbow']:.1f} | {sec_text} |")
    systems = [s for s in SYSTEMS if s in run.scores and (
        run.scores[s]["frames"] or any(run.scores[s].get("partial_per_joint_mm", {}).values()))]

    def cell(system, joint):
        s = run.scores[system]
        if s["frames"]:
            return _f(s["per_joint_mm"][joint])
        part = s["partial_per_joint_mm"][joint]  # no complete frame: per joint where given
        return "-" if part is None else f"{part[0]:.1f} ({part[1]} frames)"

    lines += ["", "Per-joint mean error (mm; a system without any complete frame: per joint on "
              "the frames that give it):", "",
              "| joint | " + " | ".join(SYSTEMS[s] for s in systems) + " |",
              "|---|" + "---|" * len(systems)]
    for joint in JOINT_NAMES:
        lines.append(f"| {joint} | " + " | ".join(cell(s, joint) for s in systems) + " |")
    return lines


def summary_table(runs: list[SequenceRun]) -> list[str]:
    """Per metric: one row per sequence, the mean over sequences, the ratio eetrack / Pose2Sim."""
    cols = [s for s in SYSTEMS if all(s in r.scores for r in runs)]
    head = ["| sequence | " + " | ".join(SYSTEMS[s] for s in cols) + " | eetrack / Pose2Sim |",
            "|---|" + "---|" * (len(cols) + 1)]
    metrics = {"mpjpe_mm": "MPJPE, 14 joints (mm)", "offset_removed_mm":
               "MPJPE with each system's mean per-joint offset removed (mm)",
               "worst_frame_mm": "worst frame (mm)", "over_100mm": "frames over 100 mm",
               "mirrored": "frames with left/right mirrored against the truth",
               "knee": "knee flexion error (deg)", "hip": "hip flexion error (deg)",
               "elbow": "elbow flexion error (deg)", "seconds": "seconds per frame"}

    def value(run, system, key):
        s = run.scores[system]
        if key == "seconds":
            return run.seconds_per_frame.get(system)
        if not s["frames"]:
            return None
        return s["flexion_error_deg"][key] if key in ("knee", "hip", "elbow") else s[key]

    def ratio(a, b):
        return a / b if a is not None and b else None

    out = []
    for key, title in metrics.items():
        digits = 3 if key == "seconds" else 0 if key in ("over_100mm", "mirrored") else 1
        out += [f"**{title}**", "", *head]
        rows = []
        for run in runs:
            vals = {s: value(run, s, key) for s in cols}
            cells = []
            for s in cols:
                cell = _f(vals[s], digits)
                if key == "mpjpe_mm" and s not in PRIMARY:
                    cell += f" ({run.scores[s]['frames']}/{run.n_frames - 1} frames)"
                cells.append(cell)
            rel = None if run.real else ratio(vals.get("eetrack"), vals.get("pose2sim"))
            out.append(f"| {run.name} | " + " | ".join(cells) + " | " + _f(rel, 2) + " |")
            if all(v is not None for v in vals.values()) and not run.real:
                rows.append(vals)
        # the mean over the rendered sequences where every system gave a value
        mean = {s: float(np.mean([r[s] for r in rows])) if rows else None for s in cols}
        out.append(f"| **mean of the {len(rows)} renders where all gave a value** | "
                   + " | ".join(_f(mean[s], digits) for s in cols) + " | "
                   + _f(ratio(mean.get("eetrack"), mean.get("pose2sim")), 2) + " |")
        out.append("")
    return out


def check_table(runs: list[SequenceRun]) -> list[str]:
    lines = ["| sequence | system | frames | limb joints mean / max (mm) | pelvis, thorax vs "
             "mean of hips, shoulders: max (mm) | pelvis, thorax vs ground truth: mean (mm) |",
             "|---|---|---|---|---|---|"]
    for run in runs:
        for system, c in run.notes["check"].items():
            s = run.scores[system]
            pj = s.get("per_joint_mm", {})
            lines.append(f"| {run.name} | {SYSTEMS[system]} | {c['frames']} | "
                         f"{_f(c['limb_mean_mm'], 4)} / {_f(c['limb_max_mm'], 4)} | "
                         f"{_f(c['pelvis_thorax_max_mm'], 4)} | {_f(pj.get('pelvis'))}, "
                         f"{_f(pj.get('thorax'))} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "compare_pose2sim")
    parser.add_argument("--sequences", nargs="+", choices=list(SEQUENCES),
                        help="the sequences to run (default: those of --set)")
    parser.add_argument("--set", choices=list(SETS), default="tuning",
                        help="tuning: the sequences eetrack's defaults were chosen on; heldout, "
                             "final: others of the same kinds (see the docstring)")
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--size", default="640x480", help="image size WxH")
    parser.add_argument("--check", action="store_true",
                        help="feed the ground truth's projections; verify ~0 mm")
    parser.add_argument("--pose2sim-env", type=Path, default=ROOT / "runs" / "pose2sim_env")
    parser.add_argument("--real", action="store_true",
                        help="also the shared Pose2Sim trial (its JSON; scored against Pose2Sim's "
                             "published result)")
    parser.add_argument("--data", type=Path, default=DATA, help="the pose2sim-balancing folder")
    parser.add_argument("--undistort", choices=("auto", "yes", "no"), default="auto",
                        help="Pose2Sim's [triangulation] undistort_points (auto: where the "
                             "calibration has distortion)")
    parser.add_argument("--track-args", default="",
                        help="options added to eetrack track, for an ablation (use another "
                             "--out: eetrack's runs are cached there)")
    args = parser.parse_args()
    TRACK_ARGS[:] = shlex.split(args.track_args)
    width, height = (int(v) for v in args.size.lower().split("x"))
    python = p2s.ensure_pose2sim(args.pose2sim_env)
    mode = "check" if args.check else "compare"
    runs = []
    names = args.sequences or list(SETS[args.set])
    for name in names:
        tag = f"{name}_{args.frames}f_{width}x{height}"
        folder = render(args.out / "sequences" / tag, name, args.frames, (width, height))
        print(f"{name}: {mode} ...", flush=True)
        run = run_sequence(name, folder, args.out / mode / tag, python, args.check,
                           args.undistort)
        runs.append(run)
        print("\n".join(sequence_table(run)) + "\n", flush=True)
    if args.real and not args.check:
        print("pose2sim_balancing (real): compare ...", flush=True)
        run = run_real(args.data, args.out / "real" / f"balancing_{args.frames}f", python,
                       args.frames, args.undistort)
        runs.append(run)
        print("\n".join(sequence_table(run)) + "\n", flush=True)
    header = [f"# eetrack against Pose2Sim {p2s.POSE2SIM_VERSION} ({mode})", "",
              "    " + " ".join(["python benchmarks/compare_pose2sim.py", *sys.argv[1:]]), ""]
    if args.check:
        body = ["## Conversion check: ground-truth projections in, joints out", "",
                *check_table(runs), ""]
    else:
        body = ["## Summary", "", *summary_table(runs)]
    body += ["## Per sequence", ""]
    for run in runs:
        body += [*sequence_table(run), "",
                 "notes: " + json.dumps(run.notes, default=str), ""]
    text = "\n".join(header + body)
    print("\n".join(header + body[: body.index("## Per sequence")]))
    suffix = ("_check" if args.check else "") + ("" if args.set == "tuning" else f"_{args.set}")
    (args.out / f"compare_pose2sim{suffix}.md").write_text(text + "\n")
    (args.out / f"compare_pose2sim{suffix}.json").write_text(json.dumps(
        [{"name": r.name, "scores": r.scores, "missing_frames": r.missing,
          "seconds_per_frame": r.seconds_per_frame, "notes": r.notes} for r in runs],
        indent=1, default=str))
    print(f"wrote {args.out / f'compare_pose2sim{suffix}.md'}")


if __name__ == "__main__":
    main()
