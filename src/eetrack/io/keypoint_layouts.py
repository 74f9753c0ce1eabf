"""Keypoint layouts of 2D pose detectors and how each gives the 15 joints.

A layout is the ordered list of keypoint names a detector writes (:data:`LAYOUTS`):

============== ===== =====================================================================
layout         K     detector
============== ===== =====================================================================
body_25        25    OpenPose BODY_25 (Neck = 1, MidHip = 8)
body_25b       25    OpenPose BODY_25B, as Pose2Sim uses it (Neck = 17, Head = 18)
coco_17        17    COCO keypoints (RTMPose, MMPose, YOLO-pose, OpenPifPaf ...)
halpe_26       26    HALPE 26 (AlphaPose, RTMPose): COCO 17 + Head, Neck, Hip, feet
blazepose_33   33    MediaPipe Pose (BlazePose)
============== ===== =====================================================================

Each of the 15 joints of docs/conventions.md (HumanEva-I definitions: head = top of the head,
thorax = base of the neck, pelvis = between the hips) is one keypoint or the mean of several
(:data:`JOINT_SOURCES`); a mean joint's confidence is the minimum of its parts':

- the 12 limb joints are the keypoints of the same name;
- ``pelvis`` is the layout's mid-hip keypoint (BODY_25 ``MidHip``, HALPE ``Hip``), else the mean of
  the two hips;
- ``thorax`` is the layout's ``Neck`` (BODY_25, BODY_25B, HALPE), else the mean of the shoulders;
- ``head`` is the layout's head top (BODY_25B ``Head``, HALPE ``Head``). BODY_25, COCO and
  BlazePose have no head top: their head joint is missing (NaN, confidence 0); no point is
  extrapolated from the face keypoints.

Known offsets between the detected points and the HumanEva joints. They are systematic, of the
detectors' training annotations, and are not corrected in 2D (a 3D fit can absorb them):

============ ================================ ================================================
joint        layouts                          detected point against the HumanEva joint
============ ================================ ================================================
l/r_hip,     all                              lateral of and below the hip joint centre: the
pelvis                                        detectors mark the greater-trochanter region, a
                                              few cm out and down; the pelvis from them (or a
                                              mid-hip keypoint) sits low
thorax       body_25, body_25b, halpe_26      ``Neck`` (and the mid-shoulder point of the
             (Neck); coco_17, blazepose_33    others) lies above and in front of the base of
             (mean of the shoulders)          the neck
head         body_25, coco_17, blazepose_33   no head top: missing (confidence 0)
head         body_25b, halpe_26               ``Head``, the top of the head
============ ================================ ================================================
"""

from __future__ import annotations

from functools import cache

from eetrack.geometry.body import JOINT_NAMES

__all__ = ["JOINT_SOURCES", "LAYOUTS", "joint_sources"]

_COCO_17 = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)
#: The first 17 HALPE keypoints: COCO's, with AlphaPose's names.
_HALPE_COCO = (
    "Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow",
    "LWrist", "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle",
)

#: Keypoint names of each layout, in the detector's order.
LAYOUTS: dict[str, tuple[str, ...]] = {
    "body_25": (
        "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
        "MidHip", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar",
        "LEar", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
    ),
    "body_25b": (
        *_HALPE_COCO, "Neck", "Head", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe",
        "RHeel",
    ),
    "coco_17": _COCO_17,
    "halpe_26": (
        *_HALPE_COCO, "Head", "Neck", "Hip", "LBigToe", "RBigToe", "LSmallToe", "RSmallToe",
        "LHeel", "RHeel",
    ),
    "blazepose_33": (
        "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
        "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
        "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
        "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
        "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
        "right_heel", "left_foot_index", "right_foot_index",
    ),
}

_LIMB_PARTS = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")


def _limbs(left: str, right: str, capitalize: bool) -> dict[str, tuple[str, ...]]:
    """``{"l_hip": ("LHip",), ...}`` for the 12 limb joints, names ``left + part``."""
    return {f"{side}_{part}": (prefix + (part.capitalize() if capitalize else part),)
            for part in _LIMB_PARTS for side, prefix in (("l", left), ("r", right))}


_OPENPOSE_LIMBS = _limbs("L", "R", capitalize=True)
_COCO_LIMBS = _limbs("left_", "right_", capitalize=False)
_OPENPOSE_HIPS = ("LHip", "RHip")
_COCO_HIPS = ("left_hip", "right_hip")
_COCO_SHOULDERS = ("left_shoulder", "right_shoulder")

#: Per layout, joint name -> the keypoints whose mean gives it (empty: the joint is missing).
JOINT_SOURCES: dict[str, dict[str, tuple[str, ...]]] = {
    "body_25": {**_OPENPOSE_LIMBS, "pelvis": ("MidHip",), "thorax": ("Neck",), "head": ()},
    "body_25b": {**_OPENPOSE_LIMBS, "pelvis": _OPENPOSE_HIPS, "thorax": ("Neck",),
                 "head": ("Head",)},
    "coco_17": {**_COCO_LIMBS, "pelvis": _COCO_HIPS, "thorax": _COCO_SHOULDERS, "head": ()},
    "halpe_26": {**_OPENPOSE_LIMBS, "pelvis": ("Hip",), "thorax": ("Neck",), "head": ("Head",)},
    "blazepose_33": {**_COCO_LIMBS, "pelvis": _COCO_HIPS, "thorax": _COCO_SHOULDERS,
                     "head": ()},
}


@cache
def joint_sources(layout: str) -> tuple[tuple[int, ...], ...]:
    """The keypoint indices that give each of the 15 joints.

    Parameters
    ----------
    layout : str
        A key of :data:`LAYOUTS`.

    Returns
    -------
    tuple of 15 tuples of int
        In :data:`eetrack.geometry.body.JOINT_NAMES` order, the indices (into the layout's
        keypoints) whose mean is the joint; an empty tuple for a missing joint.
    """
    names = LAYOUTS[layout]
    sources = JOINT_SOURCES[layout]
    return tuple(tuple(names.index(k) for k in sources[joint]) for joint in JOINT_NAMES)
