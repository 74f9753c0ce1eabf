"""The detector's segment lengths against the truth: where keypoints are not joint centres.

    python benchmarks/keypoint_lengths.py [--out runs/compare_pose2sim] [--frames N]

For every render with three or more cameras that ``benchmarks/compare_pose2sim.py`` made and
detected (``OUT/sequences/*/keypoints2d.npz``: BlazePose), the keypoints are triangulated as
``eetrack track`` triangulates them (:func:`eetrack.observation.keypoints.people.
triangulate_sequence`) and every segment's length, the median over the first ``--frames``
frames (default the start frames an automatic start measures, ``TrackConfig.start_frames``),
is divided by the same median of the ground truth's
joints. Prints one row per render and the means over the CMU walks and the procedural gaits
(the kinds of :data:`compare_pose2sim.SEQUENCES`):
a ratio below 1 is a segment the keypoints make short (BlazePose's hips sit inside the joint
centres: ``eetrack.inference.start.KEYPOINT_WIDTHS``).
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

import compare_pose2sim as cmp
from eetrack.geometry.body import LENGTH_JOINTS, J
from eetrack.inference.tracker import TrackConfig
from eetrack.io.keypoints import to_joints15
from eetrack.io.sequence import SequenceFolder
from eetrack.observation.keypoints.people import triangulate_sequence

SEGMENTS = ("hip_width", "l_clavicle", "r_clavicle", "torso", "l_thigh", "r_thigh", "l_shin",
            "r_shin", "l_upperarm", "r_upperarm", "l_forearm", "r_forearm")


def length_ratios(folder: Path, frames: int) -> np.ndarray:
    """(len(SEGMENTS),) triangulated over true median lengths of one sequence (NaN: unseen)."""
    with SequenceFolder.open(folder) as seq:
        xy, confidence = to_joints15(seq.keypoints.most_confident_person())
        triangulated = triangulate_sequence(xy, confidence, seq.cameras).joints[:frames]
        truth = seq.groundtruth.joints[:frames]

    def median(joints, name):
        a, b = LENGTH_JOINTS[name]
        d = np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1)
        return np.nanmedian(d) if np.isfinite(d).any() else np.nan

    return np.array([median(triangulated, n) / median(truth, n) for n in SEGMENTS])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/compare_pose2sim"))
    parser.add_argument("--frames", type=int, default=TrackConfig().start_frames)
    args = parser.parse_args()
    kinds = {}  # render folder -> its cmp.SEQUENCES entry (the folder is NAME_<frames>f_<W>x<H>)
    for folder in sorted((args.out / "sequences").glob("*")):
        entry = cmp.SEQUENCES.get(folder.name.rsplit("_", 2)[0])
        if entry is not None and entry[1] >= 3 and (folder / "keypoints2d.npz").is_file():
            kinds[folder] = entry
    folders = list(kinds)
    if not folders:
        raise SystemExit(f"{args.out}/sequences: no detected render with 3 or more cameras "
                         "(run benchmarks/compare_pose2sim.py first)")
    print("| render | " + " | ".join(SEGMENTS) + " |")
    print("|---" * (len(SEGMENTS) + 1) + "|")
    rows = {}
    for folder in folders:
        rows[folder.name] = length_ratios(folder, args.frames)
        print(f"| {folder.name} | " + " | ".join(f"{v:.2f}" for v in rows[folder.name]) + " |")
    procedural = np.array([not str(kinds[f][0]).endswith(".bvh") for f in folders])
    table = np.array(list(rows.values()))
    with warnings.catch_warnings():  # a segment no render of a kind saw: NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        for label, which in (("mean, CMU walks", ~procedural), ("mean, procedural", procedural)):
            means = np.nanmean(table[which], axis=0)
            print(f"| **{label}** ({which.sum()}) | " + " | ".join(f"{v:.2f}" for v in means)
                  + " |")


if __name__ == "__main__":
    main()
