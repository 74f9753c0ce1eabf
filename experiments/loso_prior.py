"""Leave-one-subject-out test of the PCA motion prior against the random-walk baseline.

    python experiments/loso_prior.py [--mocap ../shared/data/mocap/cmu-walks] [--per-subject 1]
                                     [--out runs/loso_prior]

For every CMU subject in the mocap folder (the file prefix before ``_`` is the subject): render
``--per-subject`` of its walks with ``eetrack synth --motion`` (3 cameras, 640x480, 60 Hz), train a
prior (K = 6) on the walks of the *other* subjects retargeted to the rendered subject's body
(measured on the sequence's first ground-truth frame, as ``train-prior --body SEQ`` does), and
track each sequence with APF at its default settings twice: ``--prior none`` (random walk over the
36-DOF pose) and ``--prior`` (the learned prior), both with the same number of likelihood
evaluations per frame. Prints one row per sequence and method and the mean per method.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from eetrack.inference.tracker import TrackConfig
from eetrack.pipeline.run import run_sequence
from eetrack.synthetic.sequences import synthesize_from_mocap
from eetrack.training.prior import train_prior

DEFAULT_MOCAP = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap" / "cmu-walks"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mocap", type=Path, default=DEFAULT_MOCAP)
    parser.add_argument("--per-subject", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("runs/loso_prior"))
    args = parser.parse_args()
    files = sorted(args.mocap.glob("*.bvh"))
    if not files:
        raise SystemExit(f"no BVH files in {args.mocap}")
    subjects = defaultdict(list)
    for f in files:
        subjects[f.stem.split("_")[0]].append(f)
    rows = []
    print(f"{'sequence':>10} {'prior':>12} {'mean mm':>8} {'worst mm':>8} {'evals/frame':>11}")
    for subject, own in subjects.items():
        others = [f for s, fs in subjects.items() if s != subject for f in fs]
        for k, motion in enumerate(own[:args.per_subject]):
            seq_path = args.out / f"{motion.stem}"
            if not seq_path.exists():
                synthesize_from_mocap(seq_path, motion, seed=k)
            prior_path = args.out / f"prior_without_{subject}_for_{motion.stem}.npz"
            train_prior(others, prior_path, body=seq_path)
            for prior in ("none", str(prior_path)):
                config = TrackConfig(method="apf", prior=prior)
                name = "random walk" if prior == "none" else "PCA prior"
                report = run_sequence(seq_path, config,
                                      args.out / f"track_{motion.stem}_{prior != 'none'}",
                                      overwrite=True, figures=False, progress=False)
                rows.append((motion.stem, name, report["mean_error_mm"],
                             report["max_frame_error_mm"],
                             report["likelihood_evaluations_per_frame"]))
                print(f"{rows[-1][0]:>10} {name:>12} {rows[-1][2]:>8.1f} {rows[-1][3]:>8.1f} "
                      f"{rows[-1][4]:>11,.0f}", flush=True)
    for name in ("random walk", "PCA prior"):
        errors = np.array([r[2] for r in rows if r[1] == name])
        worst = max(r[3] for r in rows if r[1] == name)
        print(f"{'mean':>10} {name:>12} {errors.mean():>8.1f} {worst:>8.1f}")


if __name__ == "__main__":
    main()
