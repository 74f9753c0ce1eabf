r"""The paper's HumanEva-I benchmark protocol in one call (:func:`run_benchmark`).

The experiment of section 4: HumanEva-I subject S1, Walking, cameras C1-C3; the motion model
learned "from the other 3D motion data of S1"; every tracker initialised from the ground truth of
the first frame; the per-joint 3D error of each method (Fig. 5), at an equal likelihood budget.

Obtaining HumanEva-I
--------------------
The data cannot be redistributed. Register at the dataset site (http://humaneva.is.tue.mpg.de,
research licence), download HumanEva-I (the ``S1`` ... ``S4`` folders with ``Calibration_Data``,
``Image_Data``, ``Mocap_Data`` and ``Sync_Data``) and apply ``Critical_Update_OFS_files.zip``
from the same page: it replaces the ``Sync_Data/*.ofs`` files with corrected ones (unzip it over
the tree). Then, with ``HumanEva`` the folder holding ``S1``::

    eetrack humaneva benchmark HumanEva --subject S1 --action Walking --trial 1 \
        --cameras C1,C2,C3 --frames validate --out humaneva_s1_walking

writes ``humaneva_s1_walking/benchmark.md`` (the table), ``benchmark.json``, the figures and one
tracking output folder per method.

Protocol
--------
1. The trial is converted into ``OUT/sequence`` (:func:`eetrack.datasets.humaneva.convert.convert`;
   reused when it is already there and holds the same trial, cameras and frames).
2. The motion prior (eqs. 6-8, K = 6) and the end-effector dynamics (eq. 9) are trained on every
   *other* mocap file of the subject in ``Mocap_Data`` (``<Action>_<trial>.mat`` of the other
   trials and actions; never the tracked file, whose frames include the tracked ones): the
   official 15 joints of every mocap row (:func:`eetrack.datasets.humaneva.pose.pose_endpoints`),
   invalid rows cut out, each valid run resampled from 120 Hz to 60 Hz and retargeted to the body
   measured on the sequence's first valid frame. Without other mocap the random walk is used and
   the report says so.
3. The appearance templates of the end-effector method are trained on the frames of the
   dataset's training partition of the same action (trial 1, synced frames 591-1203 for S1
   Walking; the first :data:`APPEARANCE_FRAMES` of them) when their video is in the tree.
4. Each method tracks from the first valid frame of the sequence, initialised from its ground
   truth. With ``particles_budget`` every method gets ``particles x layers = particles_budget``
   (``pf`` one layer, ``apf`` its annealing layers); otherwise each keeps its default, which
   :data:`eetrack.inference.methods.DEFAULT_PARTICLES` makes equal.
5. Errors are HumanEva's official ones (:func:`eetrack.datasets.humaneva.joints.official_error_mm`),
   absolute and pelvis-relative, in millimetres, on the 20 official end points of the mocap, over
   the tracked frames with valid ground truth (the initialisation frame excluded). A method's 15
   joints are turned into 20 end points as the official construction makes them
   (:func:`eetrack.datasets.humaneva.joints.endpoints_from_joints`: every end point at its joint
   except
   the thorax's two, placed on either side of it as the construction does for that pelvis,
   thorax and head top and the subject's torso radius). Per term the report gives the official
   term (:data:`TERM_POINTS` names the ground-truth point(s) it measures), the 15-joint error of
   the same joint (as ``eetrack evaluate``) and the official term of the ground truth's own 15
   joints (what the mapping to 20 end points alone costs: 0 where the ground truth follows the
   construction). The two errors name the same point wherever the term has one end point, and
   for the elbows and knees where their two ground-truth end points meet; the thorax term
   averages the distances to two points of the ground truth that lie on either side of the
   thorax joint, and differs from the thorax joint's error by at most the distance between the
   estimate's and the ground truth's offset of those points from the thorax.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Sequence
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from eetrack.datasets.humaneva.convert import convert, parse_frames
from eetrack.datasets.humaneva.joints import (
    JOINT_ENDPOINTS,
    endpoints_from_joints,
    joints_from_endpoints,
    official_error_mm,
    official_terms_mm,
)
from eetrack.datasets.humaneva.layout import ACTIONS, TRIALS, HumanEvaError, partition_frames
from eetrack.datasets.humaneva.mocap import read_mocap
from eetrack.datasets.humaneva.pose import pose_endpoints
from eetrack.datasets.humaneva.trial import HumanEvaTrial
from eetrack.geometry.body import JOINT_NAMES
from eetrack.inference.methods import METHODS
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.safe_write import write_text
from eetrack.io.sequence import SequenceFolder, body_shape_for
from eetrack.mocap.joints import resample, split_at_jumps
from eetrack.motion.prior import fit_prior, save_prior
from eetrack.observation.limbs.appearance import AppearanceError
from eetrack.reporting import plots
from eetrack.reporting.evaluation import joint_errors_mm
from eetrack.reporting.outputs import write_outputs
from eetrack.training.appearance import train_appearance

__all__ = ["APPEARANCE_FRAMES", "TERM_POINTS", "evaluate", "prior_training_clips",
           "run_benchmark"]

#: the methods of the comparison, in report order
MOCAP_FPS = 120.0
PRIOR_FPS = 60.0
PRIOR_COMPONENTS = 6
#: training-partition frames converted for the appearance templates (one second is a gait cycle)
APPEARANCE_FRAMES = 120
_MAT_NAME = re.compile(r"(?P<action>[A-Za-z]+)_(?P<trial>\d)\.mat")
_ELBOW = ("upper{S}ArmDistal and lower{S}ArmProximal, the mean of the two distances; one point, "
          "the joint, when the humerus z axis runs from {S}HUO to {S}CLO")
_KNEE = ("upper{S}LegDistal and lower{S}LegProximal ({S}FEO), the mean of the two distances; one "
         "point, the joint, when the femur z axis runs from {S}FEO to {S}FEP")
#: the ground-truth point(s) each official term measures (docs/humaneva-format.md, 5.4 and 7)
TERM_POINTS: dict[str, str] = {
    "pelvis": "torsoDistal (PELO - 50 mm x_pel) = the pelvis joint",
    "thorax": "torsoProximal and headProximal (TRXO), the mean of the two distances; the thorax "
              "joint is their midpoint",
    "l_shoulder": "upperLArmProximal (LCLO) = the joint",
    "l_elbow": _ELBOW.format(S="L"),
    "l_wrist": "lowerLArmDistal = the joint",
    "r_shoulder": "upperRArmProximal (RCLO) = the joint",
    "r_elbow": _ELBOW.format(S="R"),
    "r_wrist": "lowerRArmDistal = the joint",
    "l_hip": "upperLLegProximal (LFEP) = the joint",
    "l_knee": _KNEE.format(S="L"),
    "l_ankle": "lowerLLegDistal = the joint",
    "r_hip": "upperRLegProximal (RFEP) = the joint",
    "r_knee": _KNEE.format(S="R"),
    "r_ankle": "lowerRLegDistal = the joint",
    "head": "headDistal (TRXO + 316.103 mm z_head) = the head joint",
}
assert tuple(TERM_POINTS) == tuple(JOINT_ENDPOINTS)


def _say(progress: bool, message: str) -> None:
    if progress:
        print(message, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- sequence
def _sequence(trial: HumanEvaTrial, root, frames, out: Path, image_format: str = "png"
              ) -> Path:
    """Convert the trial's frames into ``out``, or check that ``out`` already holds them."""
    files = trial.files
    first, last = parse_frames(frames, files.subject, files.action, files.trial,
                               trial.last_frame())
    marker = out / "humaneva.npz"
    if not marker.is_file():
        if out.exists() and any(out.iterdir()):
            raise HumanEvaError(f"{out}: exists but holds no complete conversion (no "
                                "humaneva.npz); delete it and run again")
        return convert(root, files.subject, files.action, files.trial, files.cameras,
                       f"{first}:{last}", out, image_format=image_format)
    with np.load(marker) as stored:
        found = (str(stored["subject"]), str(stored["action"]), int(stored["trial"]),
                 tuple(str(c) for c in stored["cameras"]), int(stored["frames"][0]),
                 int(stored["frames"][-1]))
    wanted = (files.subject, files.action, files.trial, files.cameras, first, last)
    if found != wanted:
        raise HumanEvaError(f"{out} holds {found[:4]} synced frames {found[4]}-{found[5]}, not "
                            f"{wanted[:4]} synced frames {first}-{last}: choose another --out "
                            "or delete it")
    return out


# -------------------------------------------------------------------------------- prior
def prior_training_clips(trial: HumanEvaTrial) -> tuple[list[np.ndarray], list[dict]]:
    """The subject's other mocap as 60 Hz clips of the official 15 joints.

    Every ``<Action>_<trial>.mat`` in the trial's ``Mocap_Data`` folder except the trial's own
    (and ``Static.mat``) is read; the joints of every mocap row are built with the subject's
    torso radius and shoulder offsets, the rows are cut at invalid rows and at discontinuities
    (:func:`eetrack.mocap.joints.split_at_jumps`), and every piece of 3 rows or more is
    resampled from 120 Hz to 60 Hz.

    Parameters
    ----------
    trial : HumanEvaTrial
        The tracked trial.

    Returns
    -------
    clips : list of ndarray of shape (T_i, 15, 3)
        Metres, 60 Hz.
    sources : list of dict
        One per file read: ``file`` and the ``frames`` and ``clips`` it gave, its ``valid_rows``
        and ``rows``, or ``error`` (why it gave none).
    """
    folder = trial.files.mocap.parent
    clips, sources = [], []
    for path in sorted(folder.glob("*.mat")):
        match = _MAT_NAME.fullmatch(path.name)
        if (path == trial.files.mocap or match is None or match["action"] not in ACTIONS
                or int(match["trial"]) not in TRIALS):
            continue
        try:
            mocap = read_mocap(path)
            endpoints, valid = pose_endpoints(mocap, np.arange(1, mocap.n_rows + 1),
                                              trial.torso_radius, trial.shoulder_offsets_m)
        except HumanEvaError as err:
            sources.append({"file": str(path), "error": str(err)})
            continue
        joints = joints_from_endpoints(endpoints)
        runs = np.split(np.arange(mocap.n_rows), np.flatnonzero(np.diff(valid.astype(int))) + 1)
        pieces = [resample(piece, MOCAP_FPS, PRIOR_FPS)
                  for run in runs if valid[run[0]]
                  for piece in split_at_jumps(joints[run], MOCAP_FPS) if len(piece) >= 3]
        clips += pieces
        sources.append({"file": str(path), "frames": sum(len(p) for p in pieces),
                        "clips": len(pieces), "valid_rows": int(valid.sum()),
                        "rows": mocap.n_rows})
    return clips, sources


def _train_prior(trial: HumanEvaTrial, shape, out: Path) -> dict:
    """Fit and save the prior (eqs. 6-9) on the subject's other mocap; the report's entry."""
    clips, sources = prior_training_clips(trial)
    entry = {"sources": sources}
    n_frames = sum(len(c) for c in clips)
    if n_frames <= PRIOR_COMPONENTS:
        entry.update(kind="random walk", path="none",
                     note=f"no other mocap of {trial.files.subject} to learn the motion prior "
                          f"from in {trial.files.mocap.parent} ({n_frames} usable frames besides "
                          f"{trial.files.mocap.name}): tracking with the random walk instead")
        return entry
    prior = fit_prior([(c, PRIOR_FPS) for c in clips], shape, PRIOR_COMPONENTS, PRIOR_FPS,
                      sources=[s["file"] for s in sources if s.get("frames")])
    save_prior(prior, out)
    entry.update(kind=f"PCA prior, K = {prior.K}", path=str(out), training_frames=n_frames,
                 explained_variance=prior.explained_variance_total)
    return entry


# --------------------------------------------------------------------------- appearance
def _train_appearance(trial: HumanEvaTrial, root, tracked: tuple[int, int], out: Path,
                      progress: bool) -> dict:
    """Eigen-templates from the action's training partition (trial 1); the report's entry."""
    files = trial.files
    try:
        first, last = partition_frames(files.subject, files.action, 1, "train")
        source = HumanEvaTrial.open(root, files.subject, files.action, 1, files.cameras)
        last = min(last, first + APPEARANCE_FRAMES - 1, source.last_frame())
        if last < first:
            raise HumanEvaError(f"the video of {files.action} trial 1 ends before its training "
                                f"partition (synced frame {first})")
        _say(progress, f"converting training frames {first}-{last} for the appearance templates")
        sequence = _sequence(source, root, f"{first}:{last}", out / "appearance_sequence",
                             image_format="jpg")
        model_path = out / "appearance.npz"
        _, summary = train_appearance([sequence], model_path)
    except (HumanEvaError, AppearanceError) as err:
        return {"path": None, "note": f"no appearance templates: no usable training-partition "
                                      f"frames in the tree ({err})"}
    entry = {"path": str(model_path), "frames": [first, last], "summary": summary}
    if files.trial == 1 and first <= tracked[1] and tracked[0] <= last:
        entry["note"] = (f"the tracked frames {tracked[0]}-{tracked[1]} overlap the appearance "
                         f"training frames {first}-{last}")
    return entry


# ------------------------------------------------------------------------------ methods
def _runnable(methods: Sequence[str], seed: int, prior: str, notes: list[str]
              ) -> dict[str, TrackConfig]:
    """The default configuration of every method this eetrack can run."""
    configs = {}
    for method in methods:
        try:
            configs[method] = TrackConfig(method=method, seed=seed, prior=prior)
        except ValueError as err:
            notes.append(f"method {method!r} skipped: this eetrack cannot run it ({err})")
    return configs


def _with_appearance(config: TrackConfig, appearance: dict, notes: list[str]) -> TrackConfig:
    if appearance["path"] is None:
        return config
    if "appearance" not in {f.name for f in fields(config)}:
        notes.append("TrackConfig has no 'appearance' setting: the ee method ran with its "
                     f"default templates, not {appearance['path']}")
        return config
    return replace(config, appearance=appearance["path"])


def _with_budget(configs: dict[str, TrackConfig], particles_budget: int | None,
                 notes: list[str]) -> dict[str, TrackConfig]:
    """Pose particles so that every method spends ``particles_budget`` weightings per frame.

    The limb filters of ``ee`` keep the share of it they have by default
    (:attr:`TrackConfig.limb_weightings`).
    """
    if particles_budget is not None:
        for method, config in configs.items():
            if config.limb_weightings:  # the limb filters keep their default share
                share = config.limb_weightings / config.weightings_per_frame
                limb_particles = max(2, round(particles_budget * share
                                              / (4 * config.endeffectors.filters.layers)))
                limbs = config.endeffectors
                config = replace(config, endeffectors=replace(
                    limbs, filters=replace(limbs.filters, particles=limb_particles)))
            particles = (particles_budget - config.limb_weightings) // config.n_layers
            if particles < 2:
                raise ValueError(f"particles_budget {particles_budget} gives {method} fewer than "
                                 f"2 particles per layer ({config.n_layers} layers)")
            configs[method] = replace(config, particles=particles)
    budgets = {m: c.weightings_per_frame for m, c in configs.items()}
    if len(set(budgets.values())) > 1:
        notes.append(f"unequal likelihood budgets (particles x layers): {budgets}; give a "
                     "particles_budget divisible by every method's layers")
    return configs


# ------------------------------------------------------------------------------- errors
def _term_means(terms: np.ndarray) -> dict[str, float]:
    """Mean of each term (T, 15) over the frames that have it, by joint name (NaN if none)."""
    kept = np.isfinite(terms)
    total = np.where(kept, terms, 0.0).sum(axis=0)
    means = np.where(kept.any(axis=0), total / np.maximum(kept.sum(axis=0), 1), np.nan)
    return dict(zip(JOINT_NAMES, means.tolist(), strict=True))


def _nan_list(values: np.ndarray) -> list:
    return [float(v) if np.isfinite(v) else None for v in values]


def evaluate(joints: np.ndarray, truth: np.ndarray, valid: np.ndarray, torso_radius: float
             ) -> dict:
    """The benchmark's errors of estimated joints against the ground truth's end points.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        The estimate, metres; turned into end points by
        :func:`eetrack.datasets.humaneva.joints.endpoints_from_joints`.
    truth : ndarray of shape (T, 20, 3)
        The ground truth's official end points, metres.
    valid : ndarray of shape (T,) of bool
        Frames to evaluate (valid ground truth); at least one.
    torso_radius : float
        The subject's ``r``, metres.

    Returns
    -------
    dict
        ``official_error_mm`` and ``official_relative_error_mm`` (means over the valid frames,
        with ``*_std_mm``); ``per_joint_error_mm``, the mean official term per joint
        (:data:`TERM_POINTS`; a term the official code drops in a frame is left out of that
        joint's mean); ``joint_error_mm``, the mean 15-joint error per joint against the ground
        truth's 15 joints (as ``eetrack evaluate``); ``per_frame_error_mm`` and
        ``per_frame_relative_error_mm`` (None where ``valid`` is False).
    """
    estimate = endpoints_from_joints(joints, torso_radius)
    absolute = np.where(valid, official_error_mm(estimate, truth), np.nan)
    relative = np.where(valid, official_error_mm(estimate, truth, relative=True), np.nan)
    joint_error = joint_errors_mm(joints[valid], joints_from_endpoints(truth[valid]))
    return {
        "official_error_mm": float(absolute[valid].mean()),
        "official_error_std_mm": float(absolute[valid].std()),
        "official_relative_error_mm": float(relative[valid].mean()),
        "official_relative_error_std_mm": float(relative[valid].std()),
        "per_joint_error_mm": _term_means(official_terms_mm(estimate[valid], truth[valid])),
        "joint_error_mm": dict(zip(JOINT_NAMES, joint_error.mean(axis=0).tolist(), strict=True)),
        "per_frame_error_mm": _nan_list(absolute),
        "per_frame_relative_error_mm": _nan_list(relative),
    }


# ------------------------------------------------------------------------------- report
def _markdown(report: dict) -> str:
    methods = report["methods"]
    lines = [f"# HumanEva-I benchmark: {report['subject']} {report['action']} trial "
             f"{report['trial']}, cameras {', '.join(report['cameras'])}", "",
             f"Synced frames {report['frames'][0]}-{report['frames'][1]}; initialised from the "
             f"ground truth of frame {report['initial_frame']}; {report['evaluated_frames']} "
             "tracked frames with valid ground truth evaluated with HumanEva's official error.",
             f"Motion prior: {report['prior']['kind']}. Appearance templates: "
             f"{report['appearance'].get('path') or 'none'}.", "",
             "| method | particles x layers | error (mm) | pelvis-relative error (mm) | "
             "s / frame | likelihood evaluations / frame |",
             "|---|---|---|---|---|---|"]
    for name, m in methods.items():
        lines.append(f"| {name} | {m['particles']} x {m['layers']} | "
                     f"{m['official_error_mm']:.1f} ± {m['official_error_std_mm']:.1f} | "
                     f"{m['official_relative_error_mm']:.1f} ± "
                     f"{m['official_relative_error_std_mm']:.1f} | {m['seconds_per_frame']:.2f} "
                     f"| {m['likelihood_evaluations_per_frame']:.0f} |")
    exact = report["exact_joints"]["per_joint_error_mm"]
    lines += ["", "Mean error per term (mm): for each method the official term / the 15-joint "
              "error of the same joint (`eetrack evaluate`); *exact 15 joints*: the official "
              "terms of the ground truth's own 15 joints, what turning 15 joints into the 20 "
              "official end points alone costs. The thorax term averages the distances to two "
              "ground-truth points on either side of the thorax joint, so it differs from the "
              "thorax joint's error; every other term measures the joint itself where its "
              "ground-truth end points meet.", "",
              "| term | ground-truth point(s) measured | exact 15 joints | "
              + " | ".join(methods) + " |", "|---" * (len(methods) + 3) + "|"]
    for joint in JOINT_NAMES:
        lines.append(f"| {joint} | {TERM_POINTS[joint]} | {exact[joint]:.1f} | "
                     + " | ".join(f"{m['per_joint_error_mm'][joint]:.1f} / "
                                  f"{m['joint_error_mm'][joint]:.1f}"
                                  for m in methods.values()) + " |")
    lines += ["", "Figures: `per_joint_error.png` (Fig. 5), `error_over_time.png`."]
    if report["notes"]:
        lines += ["", "Notes:", "", *[f"- {n}" for n in report["notes"]]]
    return "\n".join(lines) + "\n"


def _synced_endpoints(seq_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The converted sequence's synced frames, (T,), and ground-truth end points, (T, 20, 3)."""
    with np.load(seq_path / "humaneva.npz") as extra:
        return extra["frames"], extra["endpoints"]


def _tracked_frames(seq_path: Path, valid: np.ndarray, n_frames: int,
                    synced: np.ndarray) -> tuple[range, np.ndarray]:
    """The frames to track and which of them have valid ground truth to evaluate.

    Returns the range from the first frame with valid ground truth to the last and, (T-1,) bool,
    which of the tracked frames after the first have valid ground truth.

    Raises
    ------
    HumanEvaError
        No valid ground truth to start from, nothing after it to track, none to evaluate.
    """
    if not valid.any():
        raise HumanEvaError(f"{seq_path}: no frame with valid ground truth to start from")
    t0 = int(np.argmax(valid))
    tracked = range(t0, n_frames)
    if len(tracked) < 2:
        raise HumanEvaError(f"{seq_path}: the first valid frame is the last one: nothing "
                            "to track")
    evaluated = np.asarray(valid[t0 + 1:])
    if not evaluated.any():
        raise HumanEvaError(f"{seq_path}: no tracked frame after {synced[t0]} has valid "
                            "ground truth to evaluate")
    return tracked, evaluated


def _trained_configs(trial_data: HumanEvaTrial, root, body_shape, frames: tuple[int, int],
                     methods: Sequence[str], seed: int, particles_budget: int | None, out: Path,
                     progress: bool, notes: list[str]) -> tuple[dict, dict, dict]:
    """The configuration of every runnable method, with the prior and appearance they use.

    Trains the motion prior on the subject's other mocap (``out/prior.npz``) and, for ``ee``,
    the limb appearance on the synced ``frames`` (first, last); appends a note to ``notes`` for
    every fallback. Returns (method -> configuration, the prior's record, the appearance's
    record), the records as :func:`run_benchmark`'s ``prior`` and ``appearance``.
    """
    _say(progress, "training the motion prior on the subject's other mocap")
    prior = _train_prior(trial_data, body_shape, out / "prior.npz")
    if "note" in prior:
        notes.append(prior["note"])
    configs = _runnable(methods, seed, prior["path"], notes)
    appearance = {"path": None}
    if "ee" in configs:
        appearance = _train_appearance(trial_data, root, frames, out, progress)
        if "note" in appearance:
            notes.append(appearance["note"])
        configs["ee"] = _with_appearance(configs["ee"], appearance, notes)
    return _with_budget(configs, particles_budget, notes), prior, appearance


def _track_methods(seq, configs: dict, tracked: range, truth: np.ndarray,
                   evaluated: np.ndarray, torso_radius: float, out: Path,
                   progress: bool) -> dict:
    """Track ``seq`` with every configuration, write each output folder and evaluate it.

    Returns
    -------
    dict
        Method -> the errors of :func:`evaluate` of its joints against ``truth`` (the tracked
        frames after the first, (T-1, 20, 3) end points) on ``evaluated`` frames, with its
        timings, budget and output folder (:func:`run_benchmark`'s ``methods``).
    """
    results = {}
    for method, config in configs.items():
        _say(progress, f"tracking with {method} ({config.n_particles} particles x "
                       f"{config.n_layers} layers)")
        result = track(seq, config, tracked, progress=progress)
        write_outputs(out / method, seq, config, result)
        results[method] = {
            **evaluate(result.joints[1:], truth, evaluated, torso_radius),
            "seconds_per_frame": float(np.mean(result.seconds_per_frame)),
            "likelihood_evaluations_per_frame": float(np.mean(result.evaluations_per_frame)),
            "particles": config.n_particles, "layers": config.n_layers,
            "likelihood_budget": config.weightings_per_frame,
            "output": str(out / method),
        }
    return results


def _frames_record(synced: np.ndarray, tracked: range, truth: np.ndarray,
                   evaluated: np.ndarray, torso_radius: float) -> dict:
    """The frames of :func:`run_benchmark`'s report and the errors of the exact 15 joints.

    ``synced``: (T,) the sequence's synced frames; ``truth``: (T-1, 20, 3) the end points of the
    tracked frames after the first; ``evaluated``: (T-1,) bool.
    """
    return {"frames": [int(synced[0]), int(synced[-1])],
            "initial_frame": int(synced[tracked.start]),
            "evaluated_frames": int(evaluated.sum()),
            "tracked_frames": [int(k) for k in synced[tracked.start + 1:]],
            "term_points": TERM_POINTS,
            "exact_joints": evaluate(joints_from_endpoints(truth), truth, evaluated,
                                     torso_radius)}


def _write_report(out: Path, report: dict, frames: np.ndarray, title: str) -> None:
    """Write ``benchmark.json``, ``benchmark.md`` and the two figures of ``report`` in ``out``.

    ``frames``: the synced frames evaluated, (T-1,).
    """
    results = report["methods"]
    write_text(out / "benchmark.json", json.dumps(report, indent=2))
    write_text(out / "benchmark.md", _markdown(report))
    plots.per_joint_error_bars({m: r["per_joint_error_mm"] for m, r in results.items()},
                               out / "per_joint_error.png",
                               title=f"{title}: averaged joint error (Fig. 5)")
    plots.error_over_time(frames,
                          {m: np.array(r["per_frame_error_mm"], dtype=float)
                           for m, r in results.items()},
                          out / "error_over_time.png", threshold_mm=150.0,
                          title=f"{title}: official error per frame")


def run_benchmark(root, subject: str = "S1", action: str = "Walking", trial: int = 1,
                  cameras: Sequence[str] = ("C1", "C2", "C3"), frames: str | None = "validate",
                  out="humaneva_benchmark", methods: Sequence[str] = METHODS,
                  particles_budget: int | None = None, seed: int = 0,
                  progress: bool = False) -> dict:
    """Run the paper's HumanEva-I protocol (module docstring) and write its report.

    Parameters
    ----------
    root : str or Path
        The HumanEva folder holding S1, S2, ...
    subject, action : str
    trial : int
    cameras : sequence of str
    frames : str or None
        ``validate``, ``train``, ``test``, ``A:B`` (synced frames, inclusive) or None (all), as
        :func:`eetrack.datasets.humaneva.convert.convert`.
    out : str or Path
        Output folder: ``sequence/`` (the converted trial), ``prior.npz``, ``appearance.npz``,
        one tracking output folder per method, ``benchmark.json``, ``benchmark.md``,
        ``per_joint_error.png`` and ``error_over_time.png``.
    methods : sequence of str
        Among :data:`METHODS`; one this eetrack cannot run is skipped with a note.
    particles_budget : int, optional
        Particles x layers of every method; by default each method's default particles.
    seed : int
        Seed of every tracker.
    progress : bool
        Print the stages and show progress bars.

    Returns
    -------
    dict
        The content of ``benchmark.json``: ``methods`` maps each method run to
        the errors of :func:`evaluate` (``official_error_mm``, ``official_relative_error_mm``,
        ``per_joint_error_mm``: the official terms, ``joint_error_mm``: the 15-joint errors,
        ...), ``seconds_per_frame``, ``likelihood_evaluations_per_frame``, ``particles``,
        ``layers``, ``likelihood_budget`` and ``output``; plus the trial, ``frames`` (synced,
        inclusive), ``initial_frame``, ``tracked_frames`` (synced frames after it),
        ``evaluated_frames`` (how many of them have valid ground truth), ``term_points``
        (:data:`TERM_POINTS`), ``exact_joints`` (the errors of :func:`evaluate` for the ground
        truth's own 15 joints), ``prior``, ``appearance`` and ``notes``.

    Raises
    ------
    HumanEvaError
        Unknown names, missing or corrupt files, frames outside the files, no valid ground truth.
    ValueError
        An unknown method, or a budget too small for a method.
    """
    if not methods or any(m not in METHODS for m in methods):
        raise ValueError(f"methods must be among {METHODS}, got {list(methods)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    trial_data = HumanEvaTrial.open(root, subject, action, trial, tuple(cameras))
    files = trial_data.files
    _say(progress, f"converting {subject} {action} {files.trial} into {out / 'sequence'}")
    seq_path = _sequence(trial_data, root, frames, out / "sequence")
    synced, endpoints = _synced_endpoints(seq_path)
    notes: list[str] = []
    with SequenceFolder.open(seq_path) as seq:
        tracked, evaluated = _tracked_frames(seq_path, seq.groundtruth.valid, seq.n_frames,
                                             synced)
        configs, prior, appearance = _trained_configs(
            trial_data, root, body_shape_for(seq, seq.groundtruth.joints[tracked.start]),
            (int(synced[0]), int(synced[-1])), methods, seed, particles_budget, out, progress,
            notes)
        truth = endpoints[tracked.start + 1:]
        results = _track_methods(seq, configs, tracked, truth, evaluated,
                                 trial_data.torso_radius, out, progress)
    if not results:
        raise ValueError(f"none of the methods {list(methods)} can run: {'; '.join(notes)}")
    report = {
        "subject": subject, "action": action, "trial": files.trial, "cameras": list(files.cameras),
        **_frames_record(synced, tracked, truth, evaluated, trial_data.torso_radius),
        "sequence": str(seq_path), "prior": prior, "appearance": appearance,
        "methods": results, "notes": notes}
    _write_report(out, report, synced[tracked.start + 1:],
                  f"HumanEva-I {subject} {action} {files.trial}")
    return report
