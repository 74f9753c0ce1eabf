"""Pose2Sim 0.10.49 on eetrack's keypoints: the project folder, the run in its own venv, the result.

Helper of ``benchmarks/compare_pose2sim.py`` (no Pose2Sim import here: Pose2Sim runs in a separate
virtual environment, :func:`ensure_pose2sim`, as a subprocess, :func:`run_pose2sim`).

The project folder that :func:`write_project` writes::

    calibration/Calib.toml      the sequence's cameras renamed cam01, cam02, ... (anipose TOML)
    pose/cam01_json/cam01.000000.json ...   OpenPose-style JSON, one file per camera and frame
    Config.toml                 written by the runner: Pose2Sim's own Demo_SinglePerson defaults
                                with :func:`config_overrides` applied

Conversions, each a trap found on the way:

- Cameras are renamed ``cam01`` ... in the sequence's order: Pose2Sim pairs the calibration's
  tables (in file order) with the ``*_json`` folders sorted by their last number.
- A frame's file is matched by the last number in its name (``cam01.000012.json`` is frame 12).
- ``pose_keypoints_2d`` is in BlazePose's own 33-keypoint order (Pose2Sim's ``BLAZEPOSE``
  skeleton reads keypoint ``id`` from position ``id``); an absent keypoint is ``0, 0, 0``
  (likelihood 0, below Pose2Sim's threshold).
- The TRC's markers carry Pose2Sim's names, not BlazePose's (``RHip``, and ``Lknee`` for the
  left knee): they are mapped back through the skeleton's ids, which the runner reads from
  Pose2Sim itself, to :data:`eetrack.io.keypoint_layouts.LAYOUTS` ``blazepose_33``. Because of
  ``Lknee`` Pose2Sim's left/right swap lookup fails for the whole skeleton ("No left/right swap
  was performed"); its ``handle_LR_swap`` is off by default anyway.
- Without videos Pose2Sim writes 30 fps into the TRC: ``frame_rate`` is set. Rows are placed by
  their time, ``frame = round(time * fps)``: the triangulation may trim frames at the start and
  ``filtering()`` drops the last frame.
- Pose2Sim writes a keypoint it never triangulated as ``0, 0, 0`` (and holds the last value over
  gaps longer than ``interp_if_gap_smaller_than``): zeros are read as missing.
- Pose2Sim ignores lens distortion unless ``[triangulation] undistort_points = true`` (its demo
  Config puts that key under ``[pose]``, where triangulation does not read it).
- ``tracked_keypoint`` (person association, not run here) defaults to ``Neck``, which BlazePose
  lacks: set to ``Nose``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from eetrack.datasets.pose2sim import joints_from_trc
from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import write_calibration_toml
from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.trc import read_trc, write_trc

POSE2SIM_VERSION = "0.10.49"
#: eetrack's layout of the default detector (MediaPipe BlazePose; Pose2Sim's ``BLAZEPOSE``)
LAYOUT = "blazepose_33"
#: Pose2Sim's skeleton of each eetrack layout it has, and a keypoint for its person association
MODELS = {"blazepose_33": ("BLAZEPOSE", "Nose"), "body_25b": ("BODY_25B", "Neck")}
#: Pose2Sim's steps run on keypoints of one person; with several, personAssociation() first
STEPS = ("triangulation", "filtering")

#: Run inside the Pose2Sim environment:
#: ``python -c RUNNER PROJECT OVERRIDES_JSON RESULT_JSON STEPS_JSON``.
RUNNER = r"""
import json, sys, time
from pathlib import Path
from importlib.metadata import version
import rtoml
from anytree import RenderTree
import Pose2Sim as package
from Pose2Sim import Pose2Sim, skeletons

project, overrides, result = Path(sys.argv[1]), json.loads(sys.argv[2]), Path(sys.argv[3])
steps = json.loads(sys.argv[4])

def update(base, new):
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            update(base[key], value)
        else:
            base[key] = value
    return base

defaults = Path(package.__file__).parent / "Demo_SinglePerson" / "Config.toml"
config = update(rtoml.load(defaults), overrides)
(project / "Config.toml").write_text(rtoml.dumps(config))
model = getattr(skeletons, config["pose"]["pose_model"])
ids = {node.name: node.id for _, _, node in RenderTree(model) if node.id is not None}
times = {}
for step in steps:
    start = time.perf_counter()
    getattr(Pose2Sim, step)(str(project / "Config.toml"))
    times[step] = time.perf_counter() - start
result.write_text(json.dumps({"version": version("pose2sim"), "skeleton_ids": ids,
                              "seconds": times, "config": config}, default=str))
"""


def camera_folder_names(n_cameras: int) -> list[str]:
    """``cam01``, ``cam02``, ...: names that Pose2Sim's sort by last number keeps in order."""
    return [f"cam{c + 1:02d}" for c in range(n_cameras)]


def write_openpose_json(pose_dir, xy: np.ndarray, confidence: np.ndarray) -> list[Path]:
    """One OpenPose-style JSON file per camera and frame.

    Parameters
    ----------
    pose_dir : str or Path
        The project's ``pose/`` folder (created).
    xy : ndarray of shape (T, C, M, K, 2)
        Pixels, NaN where absent.
    confidence : ndarray of shape (T, C, M, K)
        0 where absent; a person slot without any keypoint is left out of ``people``.

    Returns
    -------
    list of Path
        The camera folders ``pose/cam01_json``, ...
    """
    xy, confidence = np.asarray(xy, dtype=float), np.asarray(confidence, dtype=float)
    T, C = confidence.shape[:2]
    folders = []
    for c, cam in enumerate(camera_folder_names(C)):
        folder = Path(pose_dir) / f"{cam}_json"
        folder.mkdir(parents=True, exist_ok=True)
        folders.append(folder)
        for t in range(T):
            people = []
            for m in range(confidence.shape[2]):
                present = (confidence[t, c, m] > 0) & np.isfinite(xy[t, c, m]).all(axis=-1)
                if not present.any():
                    continue
                values = np.zeros((confidence.shape[3], 3))
                values[present, :2] = xy[t, c, m][present]
                values[present, 2] = confidence[t, c, m][present]
                people.append({"person_id": [-1], "pose_keypoints_2d": values.ravel().tolist()})
            (folder / f"{cam}.{t:06d}.json").write_text(
                json.dumps({"version": 1.3, "people": people}))
    return folders


def write_calib(path, cameras: list[Camera]) -> Path:
    """The cameras as a Pose2Sim ``Calib.toml``, renamed :func:`camera_folder_names`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    renamed = [Camera(name, c.size, c.K, c.dist, c.R, c.t)
               for name, c in zip(camera_folder_names(len(cameras)), cameras, strict=True)]
    write_calibration_toml(path, renamed)
    return path


def write_project(project, cameras: list[Camera], xy: np.ndarray, confidence: np.ndarray) -> Path:
    """A Pose2Sim trial folder (module docstring) for these cameras and detections."""
    project = Path(project)
    if project.exists():
        shutil.rmtree(project)
    write_calib(project / "calibration" / "Calib.toml", cameras)
    write_openpose_json(project / "pose", xy, confidence)
    return project


def config_overrides(project, fps: float, undistort: bool, layout: str = LAYOUT) -> dict:
    """What :data:`RUNNER` changes in Pose2Sim's default ``Config.toml``, and why (docstring)."""
    model, tracked = MODELS[layout]
    rate = int(round(fps)) if abs(fps - round(fps)) < 1e-9 else float(fps)
    return {
        "project": {"project_dir": str(Path(project).resolve()), "frame_rate": rate,
                    "multi_person": False},
        "pose": {"pose_model": model},
        "personAssociation": {"single_person": {"tracked_keypoint": tracked}},
        "triangulation": {"undistort_points": bool(undistort), "handle_LR_swap": False,
                          "make_c3d": False},
        "filtering": {"display_figures": False, "save_filt_plots": False, "make_c3d": False},
    }


def _version(python: Path) -> str | None:
    if not python.is_file():
        return None
    done = subprocess.run([str(python), "-c", "from importlib.metadata import version; "
                           "print(version('pose2sim'))"], capture_output=True, text=True)
    return done.stdout.strip() if done.returncode == 0 else None


def ensure_pose2sim(env: Path) -> Path:
    """The Python of a virtual environment with ``pose2sim==0.10.49``, created when missing.

    Returns
    -------
    Path
        ``env/bin/python``.
    """
    env = Path(os.path.abspath(env))  # absolute (not resolved: the venv's python is a link),
    python = env / "bin" / "python"  # since Pose2Sim runs in its project's folder
    if _version(python) == POSE2SIM_VERSION:
        return python
    print(f"creating {env} with pose2sim=={POSE2SIM_VERSION} (pip, once)", flush=True)
    if not python.is_file():
        subprocess.run([sys.executable, "-m", "venv", str(env)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "-q", f"pose2sim=={POSE2SIM_VERSION}"],
                   check=True)
    found = _version(python)
    if found != POSE2SIM_VERSION:
        raise RuntimeError(f"{env}: pose2sim {found} after pip install, expected "
                           f"{POSE2SIM_VERSION}")
    return python


def run_pose2sim(python: Path, project, fps: float, undistort: bool, layout: str = LAYOUT,
                 steps: tuple[str, ...] = STEPS, prefix: tuple[str, ...] = (),
                 env: dict | None = None) -> dict:
    """``triangulation()`` then ``filtering()`` (``steps``) in the Pose2Sim environment.

    ``prefix`` goes before the command (``taskset -c 0`` to pin it), ``env`` replaces the
    environment (this process's by default).

    Returns
    -------
    dict
        ``version``, ``skeleton_ids`` (marker name -> BlazePose keypoint index), ``seconds``
        (per step, wall clock in the subprocess, imports excluded), ``config`` (as run),
        ``wall_seconds`` (the whole subprocess) and ``log`` (its output file).
    """
    project = Path(project).resolve()
    result = project / "pose2sim_result.json"
    log = project / "pose2sim_output.log"
    env = {**(os.environ if env is None else env), "MPLBACKEND": "Agg",
           "QT_QPA_PLATFORM": "offscreen"}
    start = time.perf_counter()
    with log.open("w") as out:
        done = subprocess.run([*prefix, str(python), "-c", RUNNER, str(project),
                               json.dumps(config_overrides(project, fps, undistort, layout)),
                               str(result), json.dumps(list(steps))],
                              stdout=out, stderr=subprocess.STDOUT, env=env, cwd=project)
    if done.returncode != 0:
        tail = log.read_text(errors="replace").splitlines()[-15:]
        raise RuntimeError(f"Pose2Sim failed on {project} (see {log}):\n" + "\n".join(tail))
    info = json.loads(result.read_text())
    info["wall_seconds"] = time.perf_counter() - start
    info["log"] = str(log)
    return info


def result_files(project) -> tuple[Path, Path]:
    """Pose2Sim's triangulated and filtered TRC files in ``project/pose-3d``."""
    folder = Path(project) / "pose-3d"
    trcs = sorted(p for p in folder.glob("*.trc") if not p.stem.endswith("_eetrack_names"))
    raw = [p for p in trcs if "filt" not in p.stem]
    filt = [p for p in trcs if "filt" in p.stem]
    if len(raw) != 1 or len(filt) != 1:
        raise RuntimeError(f"{folder}: expected one triangulated and one filtered TRC, found "
                           f"{[p.name for p in trcs]}")
    return raw[0], filt[0]


def trc_joints(path, skeleton_ids: dict[str, int], fps: float, n_frames: int,
               layout: str = LAYOUT) -> np.ndarray:
    """A Pose2Sim TRC as the 15 joints of every sequence frame, NaN where it has no row.

    The markers are renamed from Pose2Sim's names to BlazePose's through ``skeleton_ids`` and
    written beside the file (``*_eetrack_names.trc``), which
    :func:`eetrack.datasets.pose2sim.joints_from_trc` reads (Y up to Z up, the 15 joints of
    ``layout``). Rows are placed at ``round(time * fps)``. A marker at exactly
    ``(0, 0, 0)`` is missing: Pose2Sim fills the gaps it cannot interpolate with the last value,
    and a keypoint it never triangulated with zeros (``fill_large_gaps_with``).

    Returns
    -------
    ndarray of shape (n_frames, 15, 3)
    """
    path = Path(path)
    names, times, points, header = read_trc(path)
    points = np.where((points == 0).all(axis=-1, keepdims=True), np.nan, points)
    unknown = [n for n in names if n not in skeleton_ids]
    if unknown:
        raise RuntimeError(f"{path}: markers {unknown} are not in Pose2Sim's skeleton")
    keypoints = LAYOUTS[layout]
    renamed = path.with_name(f"{path.stem}_eetrack_names.trc")
    write_trc(renamed, [keypoints[skeleton_ids[n]] for n in names], times, points,
              rate_hz=float(header.get("DataRate", fps)))
    joints, rate = joints_from_trc(renamed, layout)
    if abs(rate - fps) > 1e-6 * fps:
        raise RuntimeError(f"{path}: DataRate {rate:g}, but the sequence runs at {fps:g} fps")
    frames = np.round(times * fps).astype(int)
    if np.abs(times * fps - frames).max() > 1e-3 or len(set(frames)) != len(frames):
        raise RuntimeError(f"{path}: row times are not distinct frames at {fps:g} fps")
    out = np.full((n_frames, joints.shape[1], 3), np.nan)
    keep = (frames >= 0) & (frames < n_frames)
    out[frames[keep]] = joints[keep]
    return out
