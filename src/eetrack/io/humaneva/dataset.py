"""HumanEva-I as distributed: files, synchronisation, the official 20 end points and 15 joints.

Restates ``../shared/humaneva/FORMAT.md`` (itself a restatement of HumanEva's support code v1.1);
section numbers below (§) refer to it. Everything returned is in metres (the dataset's Vicon world
is millimetres, Z up; eetrack's is metres, Z up, so only the unit changes).

Tree (§1)::

    <root>/S1/Calibration_Data/<camera>.cal            22 numbers, Bouguet convention (§9)
    <root>/S1/Image_Data/<Action>_<trial>_(<camera>).avi
    <root>/S1/Sync_Data/<Action>_<trial>_(<camera>).ofs   im_st mc_st mc_sc (§4)
    <root>/S1/Mocap_Data/<Action>_<trial>.mat  Static.mat  S1.mp

Frame numbers. A *synced frame* ``k = 1, 2, ...`` (the numbers of the dataset's partitions, §8)
is at the fractional, 1-based mocap row ``t_k = T0 + (k - 1) S`` and at the 1-based video frame
``start_c + k - 1`` of camera ``c`` (0-based ``start_c + k - 2``, the ``aviread`` / VideoPose3D
convention), with ``T0, S, start_c`` from the official multi-camera rule over every camera whose
``.ofs`` is present (:func:`synchronise`). Because the XVID decoder repeated the first video
frames, synced frames 1-5 of trials 1 and 2 are never used (:data:`XVID_SKIP`).

Pose (§5). The 20 limb end points (:data:`ENDPOINT_NAMES`) are built from the Plug-in-Gait
virtual points exactly as ``mocap_stream/cur_frame`` does, with one deliberate difference: a
segment rotation between two mocap rows is interpolated with a standard (shortest-path) slerp,
not the toolbox slerp that can take the long way round (§5.2); at integer rows both agree. A frame
is invalid (§6) when one of the 39 physical markers is missing (coordinate sum 0) in row
``floor(t)`` or ``ceil(t)``; where the official code would warn (a needed virtual point missing:
identity axes) or stop (axes not orthogonal, "Bad marker data", tested here on |dot|) the frame
is invalid too and its end points are NaN. ``r``, the torso radius that tilts the torso, comes
from ``Static.mat`` as officially; without it, from the dynamic trial (rows with both shoulder
markers). Labels are POINT/LABELS followed by LABELS2, ... (C3D files with over 255 points).

Joints (§7). eetrack's 15 joints (DESIGN.md) are HumanEva's common 15 joints in the same order;
:data:`JOINT_ENDPOINTS` names the end points averaged into each one.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import scipy.io
from scipy.spatial.transform import Rotation

from eetrack.geometry.body import JOINT_NAMES, REFERENCE_RADII_M
from eetrack.geometry.cameras import Camera
from eetrack.io.calibration import CalibrationError, read_humaneva_cal

__all__ = [
    "ACTIONS",
    "CAMERAS",
    "ENDPOINT_NAMES",
    "JOINT_ENDPOINTS",
    "SUBJECTS",
    "HumanEvaError",
    "HumanEvaTrial",
    "Mocap",
    "SyncOffsets",
    "Synchronisation",
    "TrialFiles",
    "body_radii_m",
    "endpoints_from_joints",
    "first_frame",
    "frame_range",
    "joints_from_endpoints",
    "locate",
    "official_error_mm",
    "pose_endpoints",
    "read_calibration",
    "read_measurements",
    "read_mocap",
    "read_ofs",
    "read_video",
    "synchronise",
    "torso_radius_m",
    "video_frame_count",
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

TORSO_OFFSET_M = 0.050  # torsoDistal lies 50 mm behind the pelvis origin (mid-ASIS)
HEAD_LENGTH_M = 0.316103  # fixed head length (L18)
MARKER_RADIUS_M = 0.007  # half the 14 mm marker
ORTHOGONALITY_TOL = 1e-4  # largest |dot| of two segment axes ("Bad marker data")

#: the 39 physical markers whose presence decides validity; "A|B": the first of either label
PHYSICAL_MARKERS = (
    "RASI", "LASI", "LPSI", "RPSI", "STRN", "T10", "C7", "CLAV", "RBAK", "LSHO", "RSHO", "LUPA",
    "RUPA", "LELB", "RELB", "LFRM|LFRA", "RFRM|RFRA", "LWRA", "LWRB", "RWRA", "RWRB", "LFIN",
    "RFIN", "LTHI", "RTHI", "LKNE", "RKNE", "LTIB", "RTIB", "LANK", "RANK", "LHEE", "RHEE",
    "LTOE", "RTOE", "LFHD", "RFHD", "LBHD", "RBHD",
)
#: Plug-in-Gait segments (origin label; columns origin, +z, +x, +y follow) turned into frames
SEGMENTS = ("PELO", "TRXO", "HEDO", "LFEO", "RFEO", "LTIO", "RTIO", "LCLO", "RCLO", "LHUO",
            "RHUO", "LRAO", "RRAO")
#: .mp parameters the official code requires (mm; HeadOffset in degrees)
REQUIRED_MEASUREMENTS = ("LKneeWidth", "RKneeWidth", "LAnkleWidth", "RAnkleWidth",
                         "LShoulderOffset", "RShoulderOffset", "LElbowWidth", "RElbowWidth",
                         "LWristWidth", "RWristWidth", "HeadOffset")
MAT_VARIABLES = ("Markers", "ParameterGroup")

#: the 20 end points of HumanEva's body_pose, in VideoPose3D's 20-joint order
ENDPOINT_NAMES = (
    "torsoDistal", "torsoProximal", "headProximal",
    "upperLArmProximal", "upperLArmDistal", "lowerLArmProximal", "lowerLArmDistal",
    "upperRArmProximal", "upperRArmDistal", "lowerRArmProximal", "lowerRArmDistal",
    "upperLLegProximal", "upperLLegDistal", "lowerLLegProximal", "lowerLLegDistal",
    "upperRLegProximal", "upperRLegDistal", "lowerRLegProximal", "lowerRLegDistal",
    "headDistal",
)
_E = {name: i for i, name in enumerate(ENDPOINT_NAMES)}
#: eetrack joint -> HumanEva end points averaged into it (§7; same order as HumanEva's 15)
JOINT_ENDPOINTS: dict[str, tuple[str, ...]] = {
    "pelvis": ("torsoDistal",),
    "thorax": ("torsoProximal", "headProximal"),
    "l_shoulder": ("upperLArmProximal",),
    "l_elbow": ("upperLArmDistal", "lowerLArmProximal"),
    "l_wrist": ("lowerLArmDistal",),
    "r_shoulder": ("upperRArmProximal",),
    "r_elbow": ("upperRArmDistal", "lowerRArmProximal"),
    "r_wrist": ("lowerRArmDistal",),
    "l_hip": ("upperLLegProximal",),
    "l_knee": ("upperLLegDistal", "lowerLLegProximal"),
    "l_ankle": ("lowerLLegDistal",),
    "r_hip": ("upperRLegProximal",),
    "r_knee": ("upperRLegDistal", "lowerRLegProximal"),
    "r_ankle": ("lowerRLegDistal",),
    "head": ("headDistal",),
}
assert tuple(JOINT_ENDPOINTS) == JOINT_NAMES
#: error_rel's terms (§7): head labels swapped, no pelvis term
_RELATIVE_TERMS = {**{k: v for k, v in JOINT_ENDPOINTS.items() if k != "pelvis"},
                   "thorax": ("torsoProximal", "headDistal"), "head": ("headProximal",)}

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


def frame_range(subject: str, action: str, trial: int, partition: str) -> tuple[int, int]:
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


# -------------------------------------------------------------------------------------- files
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


def _existing(path: Path, what: str) -> Path:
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
        _existing(sync_dir / f"{stem}_({camera}).ofs", f"sync file of camera {camera}")
    static = base / "Mocap_Data" / "Static.mat"
    return TrialFiles(
        subject=subject, action=action, trial=trial, cameras=cameras,
        calibration={c: _existing(base / "Calibration_Data" / f"{c}.cal", f"calibration of {c}")
                     for c in cameras},
        videos={c: _existing(base / "Image_Data" / f"{stem}_({c}).avi", f"video of camera {c}")
                for c in cameras},
        sync={c: sync_dir / f"{stem}_({c}).ofs" for c in CAMERAS
              if (sync_dir / f"{stem}_({c}).ofs").is_file()},
        mocap=_existing(base / "Mocap_Data" / f"{stem}.mat", "mocap file"),
        measurements=_existing(base / "Mocap_Data" / f"{subject}.mp", "actor measurements"),
        static=static if static.is_file() else None,
    )


def _numbers(path: Path, count: int, what: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in _existing(path, what).read_text().split()])
    except (ValueError, UnicodeDecodeError) as err:
        raise HumanEvaError(f"{path}: {what} must hold only numbers: {err}") from None
    if values.shape != (count,) or not np.isfinite(values).all():
        raise HumanEvaError(f"{path}: {what} must hold {count} finite numbers, got {values.size}")
    return values


def read_calibration(path, name: str | None = None) -> Camera:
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
    _existing(path, "calibration file")
    try:
        return read_humaneva_cal(path, name=name, size=IMAGE_SIZE)
    except (CalibrationError, UnicodeDecodeError) as err:
        raise HumanEvaError(str(err)) from None


# --------------------------------------------------------------------------- synchronisation
@dataclass(frozen=True)
class SyncOffsets:
    """One camera's ``.ofs``: first image frame, its mocap row and mocap rows per image frame."""

    image_start: float
    mocap_start: float
    mocap_per_image: float

    def mocap_row(self, image_frame):
        """1-based (fractional) mocap row of 1-based image frames: ``mc_st + (i - im_st) mc_sc``.

        Parameters
        ----------
        image_frame : float or ndarray of shape (N,)

        Returns
        -------
        float or ndarray of shape (N,)
        """
        frames = np.asarray(image_frame, dtype=np.float64)
        return self.mocap_start + (frames - self.image_start) * self.mocap_per_image


def read_ofs(path) -> SyncOffsets:
    """Read a ``.ofs`` synchronisation file (three numbers, §4)."""
    path = Path(path)
    im_st, mc_st, mc_sc = _numbers(path, 3, "sync file (im_st mc_st mc_sc)")
    if mc_sc <= 0:
        raise HumanEvaError(f"{path}: mocap rows per image frame must be positive, got {mc_sc}")
    return SyncOffsets(im_st, mc_st, mc_sc)


@dataclass(frozen=True)
class Synchronisation:
    """Synced frames ``k = 1, 2, ...`` of a multi-camera trial (official rule, §4).

    Attributes
    ----------
    mocap_start : float
        ``T0``, the 1-based mocap row of synced frame 1.
    mocap_per_frame : float
        ``S``, mocap rows per synced frame (the mean ``mc_sc``).
    video_start : dict of str to int
        ``start_c``, the 1-based video frame of synced frame 1 per camera.
    """

    mocap_start: float
    mocap_per_frame: float
    video_start: dict[str, int]

    def mocap_time(self, k) -> np.ndarray:
        """1-based fractional mocap rows ``T0 + (k - 1) S`` of synced frames ``k`` (N,) -> (N,)."""
        return self.mocap_start + (np.asarray(k, dtype=np.float64) - 1.0) * self.mocap_per_frame

    def video_index(self, camera: str, k) -> np.ndarray:
        """0-based video frame indices ``start_c + k - 2`` of synced frames ``k`` (N,) -> (N,)."""
        return self.video_start[camera] + np.asarray(k, dtype=np.int64) - 2

    def last_frame(self, n_mocap_rows: int, n_video_frames: Mapping[str, int]) -> int:
        """Last synced frame with mocap (``floor((rows - T0) / S)``) and every camera's video."""
        last = int(np.floor((n_mocap_rows - self.mocap_start) / self.mocap_per_frame))
        for camera, n in n_video_frames.items():
            last = min(last, n - self.video_start[camera])
        return last


def synchronise(offsets: Mapping[str, SyncOffsets]) -> Synchronisation:
    """The official multi-camera synchronisation (``sync_stream``, §4).

    Parameters
    ----------
    offsets : mapping of str to SyncOffsets
        Per camera; used in :data:`CAMERAS` order (C1, C2, C3, BW1..BW4). Give every camera of the
        trial to reproduce the dataset's frame numbers.

    Returns
    -------
    Synchronisation
    """
    unknown = sorted(set(offsets) - set(CAMERAS))
    if unknown or not offsets:
        raise HumanEvaError(f"synchronise: need offsets of cameras among {CAMERAS}, "
                            f"got {sorted(offsets)}")
    order = [c for c in CAMERAS if c in offsets]
    first = offsets[order[0]]
    T0, S = first.mocap_start, 0.0
    start = {}
    for camera in order:
        o = offsets[camera]
        start[camera] = o.image_start + (T0 - o.mocap_start) / o.mocap_per_image
        S += o.mocap_per_image
    S /= len(order)
    lowest = min(start.values())
    T0 -= S * (lowest - 1.0)
    start = {c: s - lowest + 1.0 for c, s in start.items()}
    if T0 < 1.0:
        start = {c: s - (T0 - 1.0) / S for c, s in start.items()}
        T0 = 1.0
    # MATLAB's round (halves away from zero; every start is >= 1 here)
    return Synchronisation(float(T0), float(S),
                           {c: int(np.floor(s + 0.5)) for c, s in start.items()})


# --------------------------------------------------------------------------------------- video
def video_frame_count(path) -> int:
    """Number of frames an AVI reports (its header)."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise HumanEvaError(f"{path}: unreadable video (OpenCV cannot open it)")
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    return n


def read_video(path, indices: np.ndarray) -> Iterator[np.ndarray]:
    """Decode frames of a video in increasing order, grabbing (not seeking) to the first one.

    Parameters
    ----------
    path : str or Path
    indices : ndarray of shape (N,) of int
        0-based, strictly increasing.

    Yields
    ------
    ndarray of shape (480, 640, 3), uint8, BGR
    """
    indices = np.asarray(indices, dtype=np.int64)
    if indices.size and (indices[0] < 0 or np.any(np.diff(indices) <= 0)):
        raise HumanEvaError(f"{path}: video frame indices must be increasing and >= 0")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise HumanEvaError(f"{path}: unreadable video (OpenCV cannot open it)")
    try:
        position = 0
        for index in indices.tolist():
            while position < index:
                if not cap.grab():
                    raise HumanEvaError(f"{path}: video ends before frame {index} (0-based)")
                position += 1
            ok, frame = cap.read()
            if not ok:
                raise HumanEvaError(f"{path}: frame {index} (0-based) could not be decoded")
            position += 1
            if frame.shape[1::-1] != IMAGE_SIZE:
                raise HumanEvaError(f"{path}: frames are {frame.shape[1]}x{frame.shape[0]}, "
                                    f"expected {IMAGE_SIZE[0]}x{IMAGE_SIZE[1]}")
            yield frame
    finally:
        cap.release()


# -------------------------------------------------------------------------------------- mocap
def _text(value) -> str:
    """A MATLAB char row or a cell holding one, as loaded by scipy, as ``str`` ('' if empty)."""
    while isinstance(value, np.ndarray) and value.dtype == object:
        if value.size != 1:
            return ""
        value = value.flat[0]
    if isinstance(value, np.ndarray):
        return "".join(str(v) for v in value.ravel()) if value.size else ""
    return str(value)


def _field(record, name: str, where: str):
    names = record.dtype.names or ()
    if name not in names:
        raise HumanEvaError(f"{where}: struct lacks field {name!r} (has {list(names)})")
    return record[name]


def _labels(parameter_group, where: str) -> tuple[str, ...]:
    """POINT/LABELS: the last group named like POINT (§2.2), its LABELS (then LABELS2, ...)."""
    groups = np.asarray(parameter_group)
    if groups.dtype.names is None:
        raise HumanEvaError(f"{where}: ParameterGroup is not a struct array")
    points = [g for g in groups.ravel() if "POINT" in _text(_field(g, "name", where))]
    if not points:
        raise HumanEvaError(f"{where}: ParameterGroup has no POINT group")
    parameters = np.asarray(_field(points[-1], "Parameter", where))
    if parameters.dtype.names is None:
        raise HumanEvaError(f"{where}: POINT group has no parameters")
    found = {}
    for p in parameters.ravel():
        match = re.fullmatch(r"LABELS(\d*)", _text(_field(p, "name", where)).strip())
        if match:
            found[int(match[1] or 1)] = p
    if not found:
        raise HumanEvaError(f"{where}: POINT group has no LABELS parameter")
    labels = []
    for number in sorted(found):
        data = np.asarray(_field(found[number], "data", where))
        if data.dtype != object:
            raise HumanEvaError(f"{where}: POINT/LABELS data must be a cell array of labels")
        labels += [_text(v).strip() for v in data.ravel()]
    return tuple(labels)


@dataclass(frozen=True, eq=False)
class Mocap:
    """Marker trajectories of one ``.mat`` file.

    Attributes
    ----------
    markers : ndarray of shape (F, P, 3)
        Metres; a point that was not reconstructed is (0, 0, 0).
    labels : tuple of str
        The P point labels (POINT/LABELS), in column order.
    path : Path
    """

    markers: np.ndarray
    labels: tuple[str, ...]
    path: Path

    @property
    def n_rows(self) -> int:
        return self.markers.shape[0]

    def find(self, name: str) -> int | None:
        """The official label lookup (§2.2): the first label containing ``name`` or contained in it.

        Returns
        -------
        int or None
            The column, None when no label matches.
        """
        for i, label in enumerate(self.labels):
            if label and (name in label or label in name):
                return i
        return None

    def column(self, name: str) -> int:
        """:meth:`find`, raising a HumanEvaError when no label matches."""
        column = self.find(name)
        if column is None:
            raise HumanEvaError(f"{self.path}: no point labelled {name!r} in POINT/LABELS")
        return column


def read_mocap(path) -> Mocap:
    """Read a HumanEva mocap ``.mat`` (§2): ``Markers`` and the POINT/LABELS of ``ParameterGroup``.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Mocap
        Markers converted from millimetres to metres.

    Raises
    ------
    HumanEvaError
        A missing file or variable, an unreadable file, ``Markers`` not of shape (F, P, 3) or not
        finite, no POINT/LABELS, or a label count different from P.
    """
    path = _existing(Path(path), "mocap file")
    try:
        mat = scipy.io.loadmat(str(path))
    except NotImplementedError:
        raise HumanEvaError(f"{path}: MATLAB v7.3 (HDF5) files are not supported; save it again "
                            "with save(..., '-v7')") from None
    except (ValueError, OSError, TypeError) as err:
        raise HumanEvaError(f"{path}: not a readable MAT file: {err}") from None
    missing = [v for v in MAT_VARIABLES if v not in mat]
    if missing:
        raise HumanEvaError(f"{path}: missing variable(s) {missing} "
                            f"(found {sorted(k for k in mat if not k.startswith('__'))})")
    markers = np.asarray(mat["Markers"])
    if markers.ndim != 3 or markers.shape[2] != 3 or markers.shape[0] < 1:
        raise HumanEvaError(f"{path}: Markers must have shape (frames, points, 3), "
                            f"got {markers.shape}")
    if not np.issubdtype(markers.dtype, np.number) or not np.isfinite(markers).all():
        raise HumanEvaError(f"{path}: Markers must hold finite numbers")
    labels = _labels(mat["ParameterGroup"], str(path))
    if len(labels) != markers.shape[1]:
        raise HumanEvaError(f"{path}: POINT/LABELS has {len(labels)} labels but Markers has "
                            f"{markers.shape[1]} points")
    markers = markers.astype(np.float64) / 1000.0
    markers.setflags(write=False)
    return Mocap(markers, labels, path)


# ------------------------------------------------------------------------------ measurements
_MP_LINE = re.compile(r"\$?\s*([A-Za-z_][\w]*)\s*=\s*(\S+)")


def read_measurements(path) -> dict[str, float]:
    """Read a Vicon subject file ``.mp`` (``$Name = value`` lines, §3).

    Returns
    -------
    dict of str to float
        As written (mm; HeadOffset in degrees), in file order.

    Raises
    ------
    HumanEvaError
        A line that is not ``$Name = number``, or a missing required parameter
        (:data:`REQUIRED_MEASUREMENTS`).
    """
    path = _existing(Path(path), "actor measurements")
    values = {}
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        match = _MP_LINE.fullmatch(line.strip())
        try:
            values[match[1]] = float(match[2])
        except (TypeError, ValueError):
            raise HumanEvaError(
                f"{path}:{number}: expected '$Name = number', got {line!r}") from None
    missing = [n for n in REQUIRED_MEASUREMENTS if _measurement(values, n) is None]
    if missing:
        raise HumanEvaError(f"{path}: missing parameter(s) {missing}")
    return values


def _measurement(values: Mapping[str, float], name: str) -> float | None:
    """The official lookup: the first parameter whose name contains ``name`` or is in it."""
    for key, value in values.items():
        if name in key or key in name:
            return value
    return None


# ---------------------------------------------------------------------------------- the pose
def _missing(points: np.ndarray) -> np.ndarray:
    """(..., 3) -> (...,): the point is (0, 0, 0)."""
    return np.all(points == 0.0, axis=-1)


def torso_radius_m(mocap: Mocap, skip_missing: bool = False) -> float:
    """The torso radius ``r = mean |LSHO - RSHO| / 2 - 7 mm`` (§3).

    Parameters
    ----------
    mocap : Mocap
        The static trial (official) or, without one, the dynamic trial.
    skip_missing : bool
        Leave out rows where a shoulder marker is missing (the official value, from the static
        trial, keeps them).

    Returns
    -------
    float
        Metres.
    """
    left = mocap.markers[:, mocap.column("LSHO")]
    right = mocap.markers[:, mocap.column("RSHO")]
    keep = ~(_missing(left) | _missing(right)) if skip_missing else np.ones(len(left), bool)
    if not keep.any():
        raise HumanEvaError(f"{mocap.path}: LSHO/RSHO are missing in every row")
    return float(np.linalg.norm(left - right, axis=-1)[keep].mean() / 2.0 - MARKER_RADIUS_M)


def _roty(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """``Ry(angle) @ v`` for the matrix rows (c, 0, -s), (0, 1, 0), (s, 0, c) (§5.4); (T, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 2], v[:, 1], s * v[:, 0] + c * v[:, 2]], axis=-1)


class _Sampler:
    """The mocap at fractional rows: points lerped, segment rotations slerped, lengths (§5)."""

    def __init__(self, mocap: Mocap, t: np.ndarray):
        t = np.asarray(t, dtype=np.float64)
        f = np.floor(t).astype(np.int64)
        if t.ndim != 1 or t.size == 0 or f.min() < 1 or np.ceil(t).max() > mocap.n_rows:
            raise HumanEvaError(f"{mocap.path}: mocap rows must be a non-empty (T,) array within "
                                f"1..{mocap.n_rows} (1-based)")
        self.mocap, self.a = mocap, t - f
        self.lo = f - 1  # 0-based row floor(t)
        self.hi = np.where(self.a > 0, f, f - 1)  # 0-based row floor(t) + 1, or floor(t) if a = 0
        self.bad = np.zeros(t.size, bool)  # needed virtual points missing or axes not orthogonal

    def rows(self, column: int) -> tuple[np.ndarray, np.ndarray]:
        m = self.mocap.markers[:, column]
        return m[self.lo], m[self.hi]

    def point(self, name: str) -> np.ndarray:
        """(T, 3): the lerped point of a label; a missing one marks the frame bad."""
        lo, hi = self.rows(self.mocap.column(name))
        self.bad |= _missing(lo) | _missing(hi)
        return (1.0 - self.a)[:, None] * lo + self.a[:, None] * hi

    def axes(self, segment: str) -> np.ndarray:
        """(T, 3, 3) world_from_segment rotation, columns x, y, z, slerped between rows."""
        o = self.mocap.column(segment)
        if o + 3 >= len(self.mocap.labels):
            raise HumanEvaError(f"{self.mocap.path}: segment {segment} needs 3 columns after "
                                f"its origin column {o}")
        ends = []
        for row in (self.lo, self.hi):
            m = self.mocap.markers[row]
            origin, zp, xp, yp = (m[:, o + i] for i in range(4))
            u = np.stack([xp - origin, yp - origin, zp - origin], axis=-1)  # columns x, y, z
            norm = np.linalg.norm(u, axis=1, keepdims=True)
            bad = (_missing(origin) | _missing(zp) | _missing(xp) | _missing(yp)
                   | np.any(norm[:, 0] == 0, axis=1))
            u = np.where(bad[:, None, None], np.eye(3), u / np.where(norm > 0, norm, 1.0))
            dots = np.abs(np.einsum("tij,tik->tjk", u, u)[:, [0, 0, 1], [1, 2, 2]])
            self.bad |= bad | np.any(dots > ORTHOGONALITY_TOL, axis=1) | (np.linalg.det(u) <= 0)
            ends.append(Rotation.from_matrix(u))
        step = (ends[0].inv() * ends[1]).as_rotvec()  # shortest path
        return (ends[0] * Rotation.from_rotvec(self.a[:, None] * step)).as_matrix()

    def length(self, a: str, b: str) -> np.ndarray:
        """(T,) mean |a - b| over rows floor(t), ceil(t), skipping rows where one is missing."""
        total, count = np.zeros(self.a.size), np.zeros(self.a.size)
        for row in (self.lo, self.hi):
            pa = self.mocap.markers[row, self.mocap.column(a)]
            pb = self.mocap.markers[row, self.mocap.column(b)]
            ok = ~(_missing(pa) | _missing(pb))
            total += np.where(ok, np.linalg.norm(pa - pb, axis=-1), 0.0)
            count += ok
        with np.errstate(invalid="ignore", divide="ignore"):
            return total / count


def _physical_valid(mocap: Mocap, sampler: _Sampler) -> np.ndarray:
    """(T,): no physical marker has coordinate sum 0 in rows floor(t), ceil(t) (§6)."""
    columns = []
    for name in PHYSICAL_MARKERS:  # "A|B": the smaller column of the spellings present
        found = [i for i in map(mocap.find, name.split("|")) if i is not None]
        if not found:
            raise HumanEvaError(f"{mocap.path}: no point labelled {name!r} in POINT/LABELS")
        columns.append(min(found))
    valid = np.ones(sampler.a.size, bool)
    for row in (sampler.lo, sampler.hi):
        valid &= np.all(mocap.markers[row][:, columns].sum(axis=-1) != 0.0, axis=1)
    return valid


def _arm(s: _Sampler, side: str, offset_m: float) -> list[np.ndarray]:
    """upperArmProximal, upperArmDistal, lowerArmProximal, lowerArmDistal of one side (T, 3)."""
    shoulder, elbow = s.point(f"{side}CLO"), s.point(f"{side}HUO")
    humerus, radius = s.axes(f"{side}HUO"), s.axes(f"{side}RAO")
    L_upper, L_lower = s.length(f"{side}CLO", f"{side}HUO"), s.length(f"{side}HUO", f"{side}RAO")
    phi = np.arctan2(offset_m / 2.0, L_upper)
    down = np.zeros((phi.size, 3))
    down[:, 2] = -L_upper
    diff = elbow - (shoulder + np.einsum("tij,tj->ti", humerus, down))  # elbow origin move
    upper_distal = shoulder + np.einsum("tij,tj->ti", humerus, _roty(down, -phi))
    lower_proximal = upper_distal + diff
    down[:, 2] = -L_lower
    lower_distal = lower_proximal + np.einsum("tij,tj->ti", radius, _roty(down, phi))
    return [shoulder, upper_distal, lower_proximal, lower_distal]


def _leg(s: _Sampler, side: str) -> list[np.ndarray]:
    """upperLegProximal, upperLegDistal, lowerLegProximal, lowerLegDistal of one side (T, 3).

    The thigh and tibia transforms are flipped (z -> -z), so the distal ends lie along -z.
    """
    hip, knee = s.point(f"{side}FEP"), s.point(f"{side}FEO")
    femur, tibia = s.axes(f"{side}FEO"), s.axes(f"{side}TIO")
    L_thigh = s.length(f"{side}FEP", f"{side}FEO")
    L_shin = s.length(f"{side}FEO", f"{side}TIO")
    return [hip, hip - L_thigh[:, None] * femur[:, :, 2], knee,
            knee - L_shin[:, None] * tibia[:, :, 2]]


def pose_endpoints(mocap: Mocap, t, torso_radius: float, shoulder_offsets_m: tuple[float, float]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The 20 end points at fractional mocap rows (``mocap_stream/cur_frame``, §5-6).

    Parameters
    ----------
    mocap : Mocap
    t : ndarray of shape (T,)
        1-based fractional mocap rows, ``1 <= t`` and ``ceil(t) <= F``.
    torso_radius : float
        ``r`` of :func:`torso_radius_m`, metres.
    shoulder_offsets_m : (float, float)
        Left and right ``ShoulderOffset`` of the ``.mp``, metres.

    Returns
    -------
    endpoints : ndarray of shape (T, 20, 3)
        Metres, :data:`ENDPOINT_NAMES` order; NaN where they cannot be computed.
    valid : ndarray of shape (T,) of bool
    """
    for segment in SEGMENTS:  # every segment must be present (the official code needs them all)
        mocap.column(segment)
    s = _Sampler(mocap, t)
    for segment in ("TRXO", "LCLO", "RCLO"):  # built by cur_frame, not used by the end points
        s.axes(segment)
    pelvis_axes = s.axes("PELO")
    pelvis = s.point("PELO")
    L1 = s.length("TRXO", "PELO")
    theta = np.arctan2(torso_radius / 2.0, L1)
    torso_distal = pelvis - TORSO_OFFSET_M * pelvis_axes[:, :, 0]
    up = np.zeros((theta.size, 3))
    up[:, 2] = L1
    torso_proximal = torso_distal + np.einsum("tij,tj->ti", pelvis_axes, _roty(up, theta))
    head_proximal = s.point("TRXO")
    head_distal = head_proximal + HEAD_LENGTH_M * s.axes("HEDO")[:, :, 2]
    points = [torso_distal, torso_proximal, head_proximal,
              *_arm(s, "L", shoulder_offsets_m[0]), *_arm(s, "R", shoulder_offsets_m[1]),
              *_leg(s, "L"), *_leg(s, "R"), head_distal]
    endpoints = np.stack(points, axis=1)
    valid = _physical_valid(mocap, s) & ~s.bad & np.isfinite(endpoints).all(axis=(1, 2))
    endpoints[s.bad] = np.nan
    return endpoints, valid


def joints_from_endpoints(endpoints: np.ndarray) -> np.ndarray:
    """eetrack's 15 joints from HumanEva's 20 end points (:data:`JOINT_ENDPOINTS`).

    Parameters
    ----------
    endpoints : ndarray of shape (T, 20, 3)

    Returns
    -------
    ndarray of shape (T, 15, 3)
        :data:`eetrack.body.JOINT_NAMES` order.
    """
    endpoints = _check_endpoints(endpoints, "endpoints")
    return np.stack([endpoints[:, [_E[e] for e in ends]].mean(axis=1)
                     for ends in JOINT_ENDPOINTS.values()], axis=1)


def endpoints_from_joints(joints: np.ndarray) -> np.ndarray:
    """The 20 end points of a 15-joint pose, each at its joint (for :func:`official_error_mm`).

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)

    Returns
    -------
    ndarray of shape (T, 20, 3)
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (len(JOINT_NAMES), 3):
        raise ValueError(f"joints must have shape (T, 15, 3), got {joints.shape}")
    out = np.empty((joints.shape[0], len(ENDPOINT_NAMES), 3))
    for j, ends in enumerate(JOINT_ENDPOINTS.values()):
        out[:, [_E[e] for e in ends]] = joints[:, j:j + 1]
    return out


def _check_endpoints(value, name: str) -> np.ndarray:
    value = np.asarray(value, dtype=np.float64)
    if value.ndim != 3 or value.shape[1:] != (len(ENDPOINT_NAMES), 3):
        raise ValueError(f"{name} must have shape (T, 20, 3), got {value.shape}")
    return value


def official_error_mm(estimate: np.ndarray, truth: np.ndarray, relative: bool = False
                      ) -> np.ndarray:
    """HumanEva's official per-frame error (``@body_pose/error.m`` / ``error_rel.m``, §7).

    The mean of 15 terms, one per joint: the distance of the joint's end point, or for the
    thorax, elbows and knees the mean of the *distances* of its two end points; a two-point term
    whose distances are both exactly 0 is dropped (the official ``any`` test). With ``relative``
    every point is taken relative to its pose's torsoDistal, the pelvis term is left out and, as
    in ``error_rel``, the thorax term pairs torsoProximal with headDistal and the head term uses
    headProximal.

    Parameters
    ----------
    estimate, truth : ndarray of shape (T, 20, 3)
        End points in metres, :data:`ENDPOINT_NAMES` order (see :func:`endpoints_from_joints`).
    relative : bool

    Returns
    -------
    ndarray of shape (T,)
        Millimetres.
    """
    estimate = _check_endpoints(estimate, "estimate")
    truth = _check_endpoints(truth, "truth")
    if estimate.shape != truth.shape:
        raise ValueError(f"estimate {estimate.shape} and truth {truth.shape} differ in shape")
    if relative:
        origin = _E["torsoDistal"]
        estimate = estimate - estimate[:, origin:origin + 1]
        truth = truth - truth[:, origin:origin + 1]
    distance = 1000.0 * np.linalg.norm(estimate - truth, axis=-1)  # (T, 20)
    terms = _RELATIVE_TERMS if relative else JOINT_ENDPOINTS
    total, count = np.zeros(len(distance)), np.zeros(len(distance))
    for ends in terms.values():
        d = distance[:, [_E[e] for e in ends]]
        keep = np.ones(len(d), bool) if len(ends) == 1 else np.any(d != 0.0, axis=1)
        total += np.where(keep, d.mean(axis=1), 0.0)
        count += keep
    return total / count


# ------------------------------------------------------------------------------ body radii
def body_radii_m(shape_mocap: Mocap, measurements: Mapping[str, float], torso_radius: float
                 ) -> dict[str, tuple[float, float]]:
    """Cone radii of eetrack's body parts from the actor's measurements (HumanEva's cone model).

    HumanEva's visualisation cones (§3), mm -> m, per eetrack part (proximal, distal):

    * thigh: ``(r + 7 mm) / 2`` at the hip, ``KneeWidth / 2`` at the knee;
    * shin: ``KneeWidth / 2``, ``AnkleWidth / 2``;
    * upper arm: ``ShoulderOffset``, ``ElbowWidth / 2``;
    * forearm: ``ElbowWidth / 2``, ``WristWidth / 2``;
    * torso: HumanEva's torso is elliptical, half-width ``r`` and half-depth ``r s`` with
      ``s = |STRN - T10| / (2 r)``; eetrack's cones are circular, so both ends get the mean
      ``r (1 + s) / 2`` of the two semi-axes;
    * head: HumanEva's head radius ``|LBHD - RFHD| / 2`` at the top; the neck end keeps eetrack's
      reference neck-to-head ratio (:data:`eetrack.body.REFERENCE_RADII_M`).

    Marker distances are means over the rows of ``shape_mocap`` where both markers exist.

    Parameters
    ----------
    shape_mocap : Mocap
        The static trial (else the dynamic one).
    measurements : mapping of str to float
        The ``.mp`` parameters (mm).
    torso_radius : float
        ``r``, metres.

    Returns
    -------
    dict of str to (float, float)
        Metres, keys of :data:`eetrack.body.PART_NAMES`.
    """
    def mm(name: str) -> float:
        return _measurement(measurements, name) / 1000.0

    def distance(a: str, b: str) -> float:
        pa = shape_mocap.markers[:, shape_mocap.column(a)]
        pb = shape_mocap.markers[:, shape_mocap.column(b)]
        keep = ~(_missing(pa) | _missing(pb))
        if not keep.any():
            raise HumanEvaError(f"{shape_mocap.path}: {a}/{b} are missing in every row")
        return float(np.linalg.norm(pa - pb, axis=-1)[keep].mean())

    torso = torso_radius * (1.0 + distance("STRN", "T10") / (2.0 * torso_radius)) / 2.0
    head = distance("LBHD", "RFHD") / 2.0
    neck_ratio = REFERENCE_RADII_M["head"][0] / REFERENCE_RADII_M["head"][1]
    radii = {"torso": (torso, torso), "head": (neck_ratio * head, head)}
    for side, s in (("l", "L"), ("r", "R")):
        knee, ankle = mm(f"{s}KneeWidth") / 2.0, mm(f"{s}AnkleWidth") / 2.0
        elbow, wrist = mm(f"{s}ElbowWidth") / 2.0, mm(f"{s}WristWidth") / 2.0
        radii[f"{side}_thigh"] = ((torso_radius + MARKER_RADIUS_M) / 2.0, knee)
        radii[f"{side}_shin"] = (knee, ankle)
        radii[f"{side}_upperarm"] = (mm(f"{s}ShoulderOffset"), elbow)
        radii[f"{side}_forearm"] = (elbow, wrist)
    bad = {k: v for k, v in radii.items() if not all(np.isfinite(r) and r > 0 for r in v)}
    if bad:
        raise HumanEvaError(f"{shape_mocap.path}: non-positive body radii {bad} from the "
                            "measurements")
    return radii


# ------------------------------------------------------------------------------------- trial
class HumanEvaTrial:
    """One trial of HumanEva-I, opened with :meth:`HumanEvaTrial.open`.

    Attributes
    ----------
    files : TrialFiles
    cameras : list of Camera
        The requested cameras, metres.
    mocap : Mocap
        The dynamic trial.
    measurements : dict of str to float
        The actor's ``.mp`` (mm).
    torso_radius : float
        ``r`` in metres, from ``Static.mat`` (official) or, without it, from the dynamic trial.
    sync : Synchronisation or None
        None when the trial has no ``.ofs`` file.
    """

    def __init__(self, files: TrialFiles, cameras: list[Camera], mocap: Mocap,
                 static: Mocap | None, measurements: dict[str, float],
                 sync: Synchronisation | None):
        self.files, self.cameras, self.mocap = files, cameras, mocap
        self.measurements, self.sync = measurements, sync
        self._shape_mocap = mocap if static is None else static
        self.torso_radius = torso_radius_m(self._shape_mocap, skip_missing=static is None)

    @classmethod
    def open(cls, root, subject: str, action: str, trial: int,
             cameras: Sequence[str] = ("C1", "C2", "C3")) -> HumanEvaTrial:
        """Locate and read a trial's calibration, synchronisation, mocap and measurements.

        Parameters
        ----------
        root : str or Path
        subject, action : str
        trial : int
        cameras : sequence of str
            May be empty to read the mocap only.

        Returns
        -------
        HumanEvaTrial
        """
        files = locate(root, subject, action, trial, cameras)
        offsets = {c: read_ofs(p) for c, p in files.sync.items()}
        static = read_mocap(files.static) if files.static is not None else None
        return cls(files, [read_calibration(files.calibration[c], c) for c in files.cameras],
                   read_mocap(files.mocap), static, read_measurements(files.measurements),
                   synchronise(offsets) if offsets else None)

    @property
    def shoulder_offsets_m(self) -> tuple[float, float]:
        return (_measurement(self.measurements, "LShoulderOffset") / 1000.0,
                _measurement(self.measurements, "RShoulderOffset") / 1000.0)

    def _require_sync(self) -> Synchronisation:
        if self.sync is None:
            raise HumanEvaError(f"{self.files.mocap}: no .ofs sync file for this trial")
        return self.sync

    def last_frame(self) -> int:
        """The last synced frame with mocap and every requested camera's video."""
        return self._require_sync().last_frame(
            self.mocap.n_rows, {c: video_frame_count(p) for c, p in self.files.videos.items()})

    def pose_at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """End points at fractional 1-based mocap rows (see :func:`pose_endpoints`).

        Returns
        -------
        endpoints : ndarray of shape (T, 20, 3)
        valid : ndarray of shape (T,) of bool
        """
        return pose_endpoints(self.mocap, t, self.torso_radius, self.shoulder_offsets_m)

    def groundtruth(self, frames) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ground truth at synced frames.

        Parameters
        ----------
        frames : ndarray of shape (T,) of int
            Synced frame numbers ``k`` (1-based).

        Returns
        -------
        endpoints : ndarray of shape (T, 20, 3)
        joints : ndarray of shape (T, 15, 3)
            Metres, :data:`eetrack.body.JOINT_NAMES` order.
        valid : ndarray of shape (T,) of bool
        """
        endpoints, valid = self.pose_at(self._require_sync().mocap_time(frames))
        return endpoints, joints_from_endpoints(endpoints), valid

    def images(self, frames) -> Iterator[list[np.ndarray]]:
        """The requested cameras' video frames at increasing synced frames.

        Yields
        ------
        list of ndarray of shape (480, 640, 3), uint8, BGR
            One image per camera, in camera order.
        """
        sync = self._require_sync()
        streams = [read_video(self.files.videos[c], sync.video_index(c, frames))
                   for c in self.files.cameras]
        yield from (list(views) for views in zip(*streams, strict=True))

    def body_radii(self) -> dict[str, tuple[float, float]]:
        """Cone radii from the measurements, see :func:`body_radii_m`."""
        return body_radii_m(self._shape_mocap, self.measurements, self.torso_radius)
