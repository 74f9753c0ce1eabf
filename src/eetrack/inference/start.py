"""How a run starts: from ground truth (benchmarks) or automatically from triangulated keypoints.

``init = "groundtruth"`` (the HumanEva protocol) measures the body on the ground truth of the first
tracked frame and starts the pose there. ``init = "auto"`` needs no ground truth: the 2D keypoints
of every camera are triangulated (:mod:`eetrack.observation.keypoints.triangulation`), then

1. the segment lengths are the medians over the first ``start_frames`` frames of the
   triangulated joints (:func:`measure_body`), the cone radii anthropometric values scaled by the
   stature (``sequence.toml [body] stature_m``, else estimated from the lengths). A width across
   the body (hips, shoulders) that the cameras see along their depths (two cameras facing each
   other across the subject) is not measured: it is the reference body's, scaled by the
   measured trunk and thighs, and ``report.json`` lists it;
2. joints the detector does not give (no head top in BlazePose, BODY_25 or COCO) or that were not
   triangulated in the start frame are completed (:func:`complete_joints`): the head top on the
   line pelvis -> thorax at the head's length, any other joint from the nearest frame that has it,
   moved with the pelvis;
3. the pose is fitted to those joints by inverse kinematics of the cone model (the state model's
   ``initial_state``) and the tracker takes over.

:class:`Start` records how it was done, for ``report.json``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eetrack.geometry.body import (
    JOINT_NAMES,
    LENGTH_JOINTS,
    REFERENCE_LENGTHS_M,
    BodyShape,
    J,
)
from eetrack.geometry.cameras import Camera
from eetrack.geometry.kinematics import impose_lengths
from eetrack.io.sequence import SequenceFolder, body_shape_for
from eetrack.observation.keypoints.triangulation import SWAPS, length_sigma

__all__ = ["INIT_MODES", "Start", "complete_joints", "measure_body"]

#: the ways a run can start
INIT_MODES = ("groundtruth", "auto")
#: joints that must be triangulated in a frame for it to measure the body or start the run
MIN_START_JOINTS = 12
#: with no such frame (two cameras, say): frames with the trunk and this many joints measure the
#: body, each limb from either side
MIN_POOLED_JOINTS = 8
#: the joints that place the trunk: pelvis, hips and thorax
ROOT_JOINTS = [J["pelvis"], J["l_hip"], J["r_hip"], J["thorax"]]
#: (parent joint, joint, segment): where a limb joint that no frame triangulates hangs
#: (the body's length table, parents before children)
HANGING = tuple((J[a], J[b], name) for name, (a, b) in LENGTH_JOINTS.items()
                if name[2:] in ("upperarm", "forearm", "thigh", "shin"))
#: joint order with left and right exchanged
MIRROR = SWAPS["all"]
#: lengths across the body, which two cameras facing each other across the subject see along
#: both their depths
WIDTHS = ("hip_width", "l_clavicle", "r_clavicle")
#: a width whose triangulated length spreads by more than this per pixel of keypoint error
#: (metres, the median over the start frames of :func:`length_sigma`) is not measured. Measured
#: on the renders of ``benchmarks/compare_pose2sim.py``: 26-33 mm with two cameras 150 degrees
#: apart, whose BlazePose widths came out at 0.3-1.2 times the truth; 5-11 mm with cameras
#: 80-120 degrees apart (two, three or four)
MAX_WIDTH_SIGMA_M = 0.015
#: per keypoint layout, the widths its keypoints do not measure whatever the cameras: BlazePose's
#: hip keypoints sit inside the hip joint centres (its triangulated hip widths came out at
#: 0.55-0.9 times the truth with 3-4 cameras on the renders of
#: ``benchmarks/compare_pose2sim.py``), so its hip width is the reference body's, scaled by the
#: torso and thighs. Other layouts' hips are measured (on the real trial's OpenPose BODY_25B the
#: reference hip width changed nothing: 25.4 against 25.5 mm from Pose2Sim's result)
KEYPOINT_WIDTHS = {"blazepose_33": ("hip_width",)}


@dataclass(frozen=True, eq=False)
class Start:
    """How a run started.

    Attributes
    ----------
    mode : {"groundtruth", "auto"}
    frame : int
        The initialisation frame.
    shape : BodyShape
        The subject's body.
    joints : ndarray of shape (15, 3)
        The joints the pose was fitted to (with the body's segment lengths).
    measured_frames : int
        Frames whose joints gave the segment lengths.
    completed : tuple of str
        Joints that were not measured in the start frame and were completed.
    assumed : tuple of str
        Lengths not measured on the keypoints, the reference body's scaled (segments no start
        frame triangulates, the layout's :data:`KEYPOINT_WIDTHS`, :data:`WIDTHS` the cameras
        cannot measure).
    """

    mode: str
    frame: int
    shape: BodyShape
    joints: np.ndarray
    measured_frames: int = 1
    completed: tuple[str, ...] = ()
    assumed: tuple[str, ...] = ()

    def unsettled(self, keypoints) -> bool:
        """Whether the run starts from keypoints with a joint completed that they give elsewhere.

        ``keypoints``: the run's :class:`~eetrack.observation.keypoints.keypoint_term.
        SubjectKeypoints` (or None). A joint the detector never gives (BlazePose's head top)
        does not count: a start from triangulated keypoints that completed only such joints is
        as settled as the keypoints are.
        """
        if self.mode != "auto" or keypoints is None:
            return False
        given = np.any(keypoints.confidence > 0, axis=(0, 1))  # (15,)
        return any(given[J[name]] for name in self.completed)

    def report(self) -> dict:
        """The ``start`` entry of ``report.json``."""
        return {"mode": self.mode, "frame": int(self.frame),
                "measured_frames": int(self.measured_frames),
                "completed_joints": list(self.completed),
                "assumed_lengths": list(self.assumed),
                "stature_m": float(self.shape.stature_m)}


def _body_scale(joints: np.ndarray) -> float:
    """The size of (T, 15, 3) joints against the reference body: their torso and thighs."""
    def median(a, b):
        d = np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1)
        return float(np.nanmedian(d)) if np.isfinite(d).any() else np.nan

    ref = REFERENCE_LENGTHS_M
    measured = median("pelvis", "thorax") + np.nanmean([median("l_hip", "l_knee"),
                                                        median("r_hip", "r_knee")])
    expected = ref["torso"] + ref["l_thigh"]
    return measured / expected if np.isfinite(measured) else 1.0


def _unmeasured_widths(joints: np.ndarray, cameras: list[Camera]) -> tuple[str, ...]:
    """The :data:`WIDTHS` that the cameras cannot measure on (T, 15, 3) joints."""
    names = []
    for name in WIDTHS:
        a, b = (joints[:, J[j]] for j in LENGTH_JOINTS[name])
        both = np.isfinite(a).all(axis=-1) & np.isfinite(b).all(axis=-1)
        if both.any() and np.median(length_sigma(a[both], b[both], cameras)) > MAX_WIDTH_SIGMA_M:
            names.append(name)
    return tuple(names)


def _reference_widths(shape: BodyShape, joints: np.ndarray, cameras: list[Camera] | None,
                      given: dict, scale: float, layout: str | None
                      ) -> tuple[BodyShape, tuple[str, ...]]:
    """``shape`` with the widths keypoints do not measure the reference's, ``scale``-d.

    Those are the :data:`KEYPOINT_WIDTHS` of ``layout`` and the widths that ``cameras`` cannot
    measure.

    ``scale``: :func:`_body_scale` of ``joints``. A length ``given`` (``sequence.toml [body]
    lengths``) is kept. Returns the shape and the lengths replaced.
    """
    unmeasured = _unmeasured_widths(joints, cameras) if cameras else ()
    never = KEYPOINT_WIDTHS.get(layout, ())
    names = tuple(n for n in WIDTHS if n not in given and (n in never or n in unmeasured))
    if not names:
        return shape, ()
    lengths = {**shape.lengths, **{n: REFERENCE_LENGTHS_M[n] * scale for n in names}}
    return BodyShape(lengths=lengths, radii=shape.radii), names


def _with_head(joints: np.ndarray, head_m: float) -> np.ndarray:
    """Joints (..., 15, 3) with a missing head top put on the line pelvis -> thorax."""
    out = np.array(joints, dtype=np.float64)
    axis = out[..., J["thorax"], :] - out[..., J["pelvis"], :]
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-9)
    missing = ~np.all(np.isfinite(out[..., J["head"], :]), axis=-1)
    out[..., J["head"], :] = np.where(missing[..., None],
                                      out[..., J["thorax"], :] + head_m * axis,
                                      out[..., J["head"], :])
    return out


def measure_body(joints: np.ndarray, sequence: SequenceFolder | None = None,
                 cameras: list[Camera] | None = None, layout: str | None = None
                 ) -> tuple[BodyShape, int, tuple[str, ...]]:
    """The subject's body from triangulated joints of several frames.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        NaN where a joint was not triangulated.
    sequence : SequenceFolder, optional
        Its ``sequence.toml [body]`` (stature, radii, lengths) applies as for a start from
        ground truth (:func:`eetrack.io.sequence.body_shape_for`).
    cameras : list of Camera, optional
        The cameras that triangulated ``joints``: a width (:data:`WIDTHS`) they cannot measure
        (:data:`MAX_WIDTH_SIGMA_M`) is the reference body's, scaled by the torso and thighs.
        Without them every width is measured.
    layout : str, optional
        The keypoint layout the joints were triangulated from: its :data:`KEYPOINT_WIDTHS`
        are the reference body's, scaled, whatever the cameras.

    Returns
    -------
    shape : BodyShape
        Every length the median over the frames that have both its joints (the head, where no
        frame has it, the reference head length scaled by the body).
    frames : int
        Frames with at least :data:`MIN_START_JOINTS` joints, which gave the lengths.
    assumed : tuple of str
        The lengths not measured, the reference body's scaled: those of segments that no
        frame triangulates (the head without a head top; each arm where every view that sees
        it is the only one), the layout's :data:`KEYPOINT_WIDTHS` and the widths the cameras
        cannot measure.
    """
    joints = np.asarray(joints, dtype=np.float64)
    seen = np.all(np.isfinite(joints), axis=-1)  # (T, 15)
    good = seen.sum(axis=-1) >= MIN_START_JOINTS
    if not good.any():  # few cameras: frames of the trunk and most limbs, both sides pooled
        good = seen[:, ROOT_JOINTS].all(axis=-1) & (seen.sum(axis=-1) >= MIN_POOLED_JOINTS)
        if not good.any():
            where = "" if sequence is None else f"{sequence.path / 'calibration.toml'}: "
            raise ValueError(f"{where}no frame has {MIN_START_JOINTS} or more triangulated "
                             f"joints, nor the trunk and {MIN_POOLED_JOINTS}: the subject cannot "
                             "be measured (are the keypoints and the calibration of the same "
                             "cameras, its translations in metres?)")
        used = joints[good]
        used = np.concatenate([used, used[:, MIRROR]])  # a limb seen on one side measures both
    else:
        used = joints[good]
    scale = _body_scale(used)
    given = (getattr(sequence, "body", None) or {}).get("lengths", {})
    unmeasured = tuple(name for name, (a, b) in LENGTH_JOINTS.items() if name not in given
                       and not np.isfinite(used[:, J[a]] - used[:, J[b]]).all(axis=-1).any())
    used = _with_head(used, REFERENCE_LENGTHS_M["head"] * scale)
    try:
        shape = body_shape_for(sequence, used)
    except ValueError:  # a limb triangulated in no frame, on neither side: reference lengths
        lengths = {k: v * scale for k, v in REFERENCE_LENGTHS_M.items()}
        shape = body_shape_for(sequence, _hanging(used, lengths))
    shape, widths = _reference_widths(shape, used, cameras, given, scale, layout)
    return shape, int(good.sum()), unmeasured + widths


def _hanging(joints: np.ndarray, lengths: dict[str, float]) -> np.ndarray:
    """Joints (..., 15, 3) whose missing limb joints hang straight down from their parents."""
    out = np.array(joints, dtype=np.float64)
    for parent, j, segment in HANGING:  # parents before children
        missing = ~np.all(np.isfinite(out[..., j, :]), axis=-1)
        out[..., j, :] = np.where(missing[..., None],
                                  out[..., parent, :] - [0.0, 0.0, lengths[segment]],
                                  out[..., j, :])
    return out


def first_rooted(joints: np.ndarray) -> int | None:
    """The first row of (T, 15, 3) joints whose pelvis, hips and thorax are all triangulated."""
    rooted = np.flatnonzero(np.isfinite(joints[:, ROOT_JOINTS]).all(axis=(1, 2)))
    return int(rooted[0]) if rooted.size else None


def complete_joints(joints: np.ndarray, t: int, shape: BodyShape,
                    reference: np.ndarray | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
    """Frame ``t``'s joints with the missing ones completed, at the body's segment lengths.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        Triangulated joints, NaN where missing.
    t : int
        The frame to complete (at least the pelvis, hips and thorax must be there).
    shape : BodyShape
    reference : ndarray of shape (15, 3), optional
        Joints to take missing ones from (moved with the pelvis), e.g. the current estimate;
        without it, the nearest frame that has the joint.

    Returns
    -------
    joints : ndarray of shape (15, 3)
    completed : tuple of str
        The names of the joints that were completed.
    """
    frame = np.array(joints[t], dtype=np.float64)
    if not np.all(np.isfinite(frame[ROOT_JOINTS])):
        raise ValueError(f"frame {t}: the pelvis, hips and thorax were not triangulated")
    missing = ~np.all(np.isfinite(frame), axis=-1)
    completed = tuple(JOINT_NAMES[j] for j in np.flatnonzero(missing))
    order = np.argsort(np.abs(np.arange(len(joints)) - t), kind="stable")
    for j in np.flatnonzero(missing):
        if j == J["head"]:
            continue
        if reference is not None and np.all(np.isfinite(reference[j])):
            frame[j] = reference[j] - reference[J["pelvis"]] + frame[J["pelvis"]]
            continue
        for s in order:
            if np.all(np.isfinite(joints[s, j])) and np.all(np.isfinite(joints[s, J["pelvis"]])):
                frame[j] = joints[s, j] - joints[s, J["pelvis"]] + frame[J["pelvis"]]
                break
    frame = _hanging(frame, shape.lengths)  # limbs no frame triangulated (two cameras, say)
    frame = _with_head(frame, shape.lengths["head"])
    if not np.all(np.isfinite(frame)):
        bad = [JOINT_NAMES[j] for j in np.flatnonzero(~np.all(np.isfinite(frame), axis=-1))]
        raise ValueError(f"frame {t}: joints {bad} were never triangulated")
    return impose_lengths(frame, shape), completed

