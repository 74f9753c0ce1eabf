"""HumanEva-I's names, its tree of files, its partitions (§1, §8) and its cameras (§9).

Section numbers (§) refer to ``docs/humaneva-format.md``. Tree (§1)::

    <root>/S1/Calibration_Data/<camera>.cal            22 numbers, Bouguet convention (§9)
    <root>/S1/Image_Data/<Action>_<trial>_(<camera>).avi
    <root>/S1/Sync_Data/<Action>_<trial>_(<camera>).ofs   im_st mc_st mc_sc (§4)
    <root>/S1/Mocap_Data/<Action>_<trial>.mat  Static.mat  S1.mp

:func:`locate` finds the files of a trial (:class:`TrialFiles`). The dataset's partitions
(:func:`partition_frames`, §8) are ranges of synced frames (:mod:`eetrack.datasets.humaneva.sync`):
trial 1
is split into validate and train, trial 2 is the test set and trial 3 is for training. Because the
XVID decoder repeated the first video frames, synced frames 1-5 of trials 1 and 2 are never used
(:data:`XVID_SKIP`, :func:`first_frame`). Every module of the package raises
:class:`HumanEvaError` for a file or name it cannot use.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import CalibrationError, read_humaneva_cal

__all__ = [
    "ACTIONS",
    "CAMERAS",
    "IMAGE_SIZE",
    "SUBJECTS",
    "TRIALS",
    "VIDEO_FPS",
    "XVID_SKIP",
    "HumanEvaError",
    "TrialFiles",
    "first_frame",
    "locate",
    "partition_frames",
    "read_camera",
    "require_file",
]

SUBJECTS = ("S1", "S2", "S3", "S4")
ACTIONS = ("Walking", "Jog", "ThrowCatch", "Gestures", "Box", "Combo")
TRIALS = (1, 2, 3)
#: in the order of the official synchronisation rule
CAMERAS = ("C1", "C2", "C3", "BW1", "BW2", "BW3", "BW4")
IMAGE_SIZE = (640, 480)
VIDEO_FPS = 60.0
#: synced frames 1..XVID_SKIP of trials 1 and 2 are not used (XVID start bug, §4)
XVID_SKIP = 5

#: synced-frame ranges, inclusive (§8): trial 1 validate, trial 1 train, trial 2 test, trial 3 train
_RANGES = {
    ("S1", "Walking"): ((6, 590), (591, 1203), (6, 1004), (1, 3238)),
    ("S1", "Jog"): ((6, 367), (368, 740), (6, 874), (1, 3175)),
    ("S1", "ThrowCatch"): ((6, 473), (474, 945), (6, 951), (1, 3453)),
    ("S1", "Gestures"): ((6, 395), (396, 801), (6, 1070), (1, 2127)),
    ("S1", "Box"): ((6, 385), (386, 789), (6, 606), (1, 1653)),
    ("S2", "Walking"): ((6, 438), (439, 876), (6, 1093), (1, 1523)),
    ("S2", "Jog"): ((6, 398), (399, 795), (6, 727), (1, 1573)),
    ("S2", "ThrowCatch"): ((6, 550), (551, 1128), (6, 1399), (1, 3340)),
    ("S2", "Gestures"): ((6, 500), (501, 901), (6, 1062), (1, 3551)),
    ("S2", "Box"): ((6, 382), (383, 734), (6, 989), (1, 3108)),
    ("S3", "Walking"): ((6, 448), (449, 939), (6, 805), (1, 2358)),
    ("S3", "Jog"): ((6, 401), (402, 842), (6, 864), (1, 1973)),
    ("S3", "ThrowCatch"): ((6, 493), (494, 1027), (6, 1000), (1, 2074)),
    ("S3", "Gestures"): ((6, 533), (534, 1102), (6, 553), (1, 1789)),
    ("S3", "Box"): ((6, 512), (513, 1021), (6, 753), (1, 1573)),
}
#: trial-2-only sequences (test set)
_TEST_ONLY = {
    ("S1", "Combo"): (6, 2602), ("S2", "Combo"): (6, 2054), ("S3", "Combo"): (6, 1798),
    ("S4", "Walking"): (6, 667), ("S4", "Jog"): (6, 590), ("S4", "ThrowCatch"): (6, 773),
    ("S4", "Gestures"): (6, 459), ("S4", "Box"): (6, 574), ("S4", "Combo"): (6, 1102),
}


class HumanEvaError(ValueError):
    """A HumanEva file or name that cannot be used; the message names the file and the problem."""


def _check_name(value, known: Sequence, what: str) -> None:
    if isinstance(value, bool) or value not in known:
        raise HumanEvaError(
            f"unknown HumanEva {what} {value!r} (known: {', '.join(map(str, known))})")


def _trial(trial) -> int:
    """A trial number given as an int or a string of digits."""
    if isinstance(trial, str) and trial.strip().isdigit():
        trial = int(trial)
    _check_name(trial, TRIALS, "trial")
    return trial


def first_frame(trial: int) -> int:
    """First usable synced frame of a trial: 6 for trials 1 and 2 (XVID rule), else 1."""
    return XVID_SKIP + 1 if trial in (1, 2) else 1


def partition_frames(subject: str, action: str, trial: int, partition: str) -> tuple[int, int]:
    """The dataset's synced-frame range of a partition (§8).

    Parameters
    ----------
    subject, action : str
    trial : int
    partition : {"validate", "train", "test"}
        Trial 1 has validate and train, trial 2 test, trial 3 train.

    Returns
    -------
    first, last : int
        Synced frame numbers ``k``, 1-based, inclusive.
    """
    _check_name(subject, SUBJECTS, "subject")
    _check_name(action, ACTIONS, "action")
    trial = _trial(trial)
    column = {(1, "validate"): 0, (1, "train"): 1, (2, "test"): 2, (3, "train"): 3}.get(
        (trial, partition))
    if column is None:
        raise HumanEvaError(f"trial {trial} has no {partition!r} partition (trial 1: validate, "
                            "train; trial 2: test; trial 3: train)")
    if (subject, action) in _RANGES:
        return _RANGES[subject, action][column]
    if column == 2 and (subject, action) in _TEST_ONLY:
        return _TEST_ONLY[subject, action]
    raise HumanEvaError(f"{subject} {action} trial {trial} has no {partition!r} partition")


@dataclass(frozen=True)
class TrialFiles:
    """The files of one trial.

    Attributes
    ----------
    calibration, videos : dict of str to Path
        Per requested camera.
    sync : dict of str to Path
        Every camera whose ``.ofs`` exists, in :data:`CAMERAS` order (the synchronisation rule
        averages over all of them).
    mocap, measurements : Path
        ``<Action>_<trial>.mat`` and ``<subject>.mp``.
    static : Path or None
        ``Static.mat`` when present.
    """

    subject: str
    action: str
    trial: int
    cameras: tuple[str, ...]
    calibration: dict[str, Path]
    videos: dict[str, Path]
    sync: dict[str, Path]
    mocap: Path
    measurements: Path
    static: Path | None


def require_file(path: Path, what: str) -> Path:
    """``path`` if it is a file, else a HumanEvaError naming it as the missing ``what``."""
    if not path.is_file():
        raise HumanEvaError(f"{path}: missing {what}")
    return path


def locate(root, subject: str, action: str, trial: int,
           cameras: Sequence[str] = ("C1", "C2", "C3")) -> TrialFiles:
    """Find the files of a trial in a HumanEva tree.

    Parameters
    ----------
    root : str or Path
        The folder holding ``S1``, ``S2``, ...
    subject, action : str
        E.g. ``"S1"``, ``"Walking"``.
    trial : int
    cameras : sequence of str
        Cameras whose calibration, video and sync file are required; may be empty (mocap only).

    Returns
    -------
    TrialFiles

    Raises
    ------
    HumanEvaError
        An unknown subject, action, trial or camera, or a missing file or folder.
    """
    root = Path(root)
    _check_name(subject, SUBJECTS, "subject")
    _check_name(action, ACTIONS, "action")
    trial = _trial(trial)
    cameras = tuple(cameras)
    for camera in cameras:
        _check_name(camera, CAMERAS, "camera")
    if len(set(cameras)) != len(cameras):
        raise HumanEvaError(f"cameras listed twice: {list(cameras)}")
    base = root / subject
    if not base.is_dir():
        found = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
        raise HumanEvaError(f"{base}: no such subject folder (found {found})")
    stem = f"{action}_{trial}"
    sync_dir = base / "Sync_Data"
    for camera in cameras:
        require_file(sync_dir / f"{stem}_({camera}).ofs", f"sync file of camera {camera}")
    static = base / "Mocap_Data" / "Static.mat"
    return TrialFiles(
        subject=subject, action=action, trial=trial, cameras=cameras,
        calibration={c: require_file(base / "Calibration_Data" / f"{c}.cal", f"calibration of {c}")
                     for c in cameras},
        videos={c: require_file(base / "Image_Data" / f"{stem}_({c}).avi", f"video of camera {c}")
                for c in cameras},
        sync={c: sync_dir / f"{stem}_({c}).ofs" for c in CAMERAS
              if (sync_dir / f"{stem}_({c}).ofs").is_file()},
        mocap=require_file(base / "Mocap_Data" / f"{stem}.mat", "mocap file"),
        measurements=require_file(base / "Mocap_Data" / f"{subject}.mp", "actor measurements"),
        static=static if static.is_file() else None,
    )


def read_camera(path, name: str | None = None) -> Camera:
    """A HumanEva ``.cal`` camera (§9), metres, 640x480.

    Parameters
    ----------
    path : str or Path
    name : str, optional
        Defaults to the file stem.

    Returns
    -------
    Camera
        ``x_cam = R X + t`` with X in metres (the file's translation is millimetres).
    """
    path = Path(path)
    require_file(path, "calibration file")
    try:
        return read_humaneva_cal(path, name=name, size=IMAGE_SIZE)
    except (CalibrationError, UnicodeDecodeError) as err:
        raise HumanEvaError(str(err)) from None
