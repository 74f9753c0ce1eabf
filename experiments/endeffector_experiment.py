"""The paper's experiment: particle filtering with and without end-effector constraints.

    python experiments/endeffector_experiment.py [--mocap ../shared/data/mocap/cmu-walks]
                                                [--cameras 3] [--out runs/endeffectors]

For every CMU subject (file prefix), one of its walks is rendered with ``eetrack synth --motion``
and tracked with a motion prior trained on the *other* subjects' walks (retargeted to the rendered
body); the limb eigen-templates are learned from the initialisation frame (the default of
``--method ee``), so neither the prior nor the templates saw the tracked motion. Every method runs
at its default settings, i.e. the same 8000 particle weightings (x cameras) per frame: ``pf``
(SIR, 8000 particles), ``apf`` (10 x 800) and ``ee`` (10 x 560 pose particles plus 4 limb filters
of 100 particles x 6 layers). Prints mean joint error, worst frame, the limb filters' elbow/knee
error, left/right shin swaps and seconds per frame; writes per-joint error bars of pf against ee
(the paper's Fig. 5) and, per run, overlays of the tracked pose (Fig. 7) and of the tracked
end-effectors (Fig. 6) into ``--out``.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from eetrack.geometry.limbs import LIMB_JOINTS
from eetrack.inference.methods import METHODS
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder, body_shape_for
from eetrack.motion.prior import load_prior
from eetrack.reporting import overlays, plots
from eetrack.reporting.outputs import write_outputs
from eetrack.synthetic.sequences import synthesize_from_mocap
from eetrack.training.prior import train_prior

DEFAULT_MOCAP = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap" / "cmu-walks"



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mocap", type=Path, default=DEFAULT_MOCAP)
    parser.add_argument("--cameras", type=int, default=3)
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--subjects", nargs="+", help="only these subjects (file prefixes)")
    parser.add_argument("--out", type=Path, default=Path("runs/endeffectors"))
    args = parser.parse_args()
    subjects = defaultdict(list)
    for f in sorted(args.mocap.glob("*.bvh")):
        subjects[f.stem.split("_")[0]].append(f)
    if not subjects:
        raise SystemExit(f"no BVH files in {args.mocap}")
    rows, per_joint = [], defaultdict(list)
    print(f"{'walk':>7} {'cams':>4} {'method':>6} {'mean mm':>8} {'worst mm':>8} "
          f"{'limb mm':>7} {'swaps':>5} {'s/frame':>7} {'evals/frame':>11}")
    for subject, own in subjects.items():
        if args.subjects and subject not in args.subjects:
            continue
        motion = own[0]
        others = [f for s, fs in subjects.items() if s != subject for f in fs]
        seq_path = args.out / f"{motion.stem}_{args.cameras}cams"
        if not seq_path.exists():
            synthesize_from_mocap(seq_path, motion, n_cameras=args.cameras, seed=0)
        prior = args.out / f"prior_without_{subject}.npz"
        train_prior(others, prior, body=seq_path)
        with SequenceFolder.open(seq_path) as seq:
            gt = seq.groundtruth
            floor = _prior_floor_mm(seq, prior)
            print(f"{motion.stem:>7} {args.cameras:>4}  prior floor (ground truth projected "
                  f"onto the prior) {floor.mean():.1f} mm; elbows/wrists "
                  f"{floor[[3, 6]].mean():.0f}/{floor[[4, 7]].mean():.0f} mm, knees/ankles "
                  f"{floor[[9, 12]].mean():.0f}/{floor[[10, 13]].mean():.0f} mm", flush=True)
            for method in args.methods:
                config = TrackConfig(method=method, prior=str(prior))
                result = track(seq, config)
                out = args.out / f"track_{motion.stem}_{args.cameras}cams_{method}"
                report = write_outputs(out, seq, config, result)
                limb_mm = np.nan
                if result.limbs is not None:
                    truth = gt.joints[result.frames][:, LIMB_JOINTS[:, 0]]
                    limb_mm = 1000 * np.linalg.norm(result.limbs[1:, :, 0] - truth[1:],
                                                    axis=-1).mean()
                    _draw_end_effectors(seq, result, out / "end_effectors.png")
                swaps = result.swaps.get("shin", 0)
                rows.append((motion.stem, method, report["mean_error_mm"],
                             report["max_frame_error_mm"], limb_mm, swaps,
                             report["seconds_per_frame"],
                             report["likelihood_evaluations_per_frame"], len(result.frames)))
                per_joint[method].append(report["per_joint_error_mm"])
                print(f"{motion.stem:>7} {args.cameras:>4} {method:>6} {rows[-1][2]:>8.1f} "
                      f"{rows[-1][3]:>8.1f} {limb_mm:>7.1f} {swaps:>5} {rows[-1][6]:>7.2f} "
                      f"{rows[-1][7]:>11,.0f}", flush=True)
    for method in args.methods:
        mine = [r for r in rows if r[1] == method]
        frames = sum(r[8] - 1 for r in mine)
        swaps = sum(r[5] for r in mine)
        limb_mm = [r[4] for r in mine if np.isfinite(r[4])]
        print(f"{'mean':>7} {args.cameras:>4} {method:>6} {np.mean([r[2] for r in mine]):>8.1f} "
              f"{max(r[3] for r in mine):>8.1f} {np.mean(limb_mm) if limb_mm else np.nan:>7.1f} "
              f"{swaps:>5} {np.mean([r[6] for r in mine]):>7.2f}   "
              f"(shin swaps per 100 frames: {100 * swaps / frames:.2f})")
    means = {m: {j: float(np.mean([d[j] for d in per_joint[m]])) for j in per_joint[m][0]}
             for m in args.methods}
    plots.per_joint_error_bars(means, args.out / f"fig5_per_joint_{args.cameras}cams.png",
                               title=f"Mean joint error, {args.cameras} cameras (Fig. 5)")


def _prior_floor_mm(seq: SequenceFolder, prior: Path) -> np.ndarray:
    """Per-joint error (15,) of the ground truth projected onto the prior's pose model, mm.

    The best a tracker confined to the prior's subspace can do on this walk.
    """
    gt = seq.groundtruth.joints[seq.groundtruth.valid]
    model = load_prior(prior).state_model(body_shape_for(seq, gt[0]), seq.fps)
    best = model.joints(np.array([model.initial_state(g) for g in gt]))
    return 1000 * np.linalg.norm(best - gt, axis=-1).mean(axis=0)


def _draw_end_effectors(seq: SequenceFolder, result, path: Path) -> None:
    """The paper's Fig. 6: the tracked forearms and shins drawn in every camera."""
    import cv2

    t = int(len(result.frames) // 2)
    frame = int(result.frames[t])
    images = []
    for c, cam in enumerate(seq.cameras):
        image = seq.image(frame, c).copy()
        for k, (a, b) in enumerate(cam.project(result.limbs[t])):
            color = (0, 0, 255) if k % 2 == 0 else (255, 128, 0)  # left red, right blue
            cv2.line(image, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)),
                     color, 3)
        images.append(image)
    overlays.overlay_grid(images, path, labels=[f"{c.name} frame {frame}" for c in seq.cameras])


if __name__ == "__main__":
    main()
