"""What each of eetrack's additions to the paper's limb filters contributes.

    python experiments/endeffector_ablation.py [--runs runs/endeffectors] [--cameras 3]

Runs ``--method ee`` on the walks and priors that ``experiments/endeffector_experiment.py`` left
in ``--runs`` (run it first), once with the defaults and once with each addition switched off:
the fusion of the output with the limb estimates (``fuse = false``: the paper's output), the trust
region around the pose prediction and the truncation of eq. (5). Prints the mean joint error per
walk and variant.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from eetrack.config.configfile import from_dict
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder
from eetrack.reporting.evaluation import summarise

VARIANTS = {
    "default": {},
    "fuse off (paper's output)": {"fuse": False},
    "trust region off": {"trust_radius_m": 100.0, "trust_angle_rad": float(np.pi)},
    "eq. (5) not truncated": {"kinematic_gate": 1e9},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, default=Path("runs/endeffectors"))
    parser.add_argument("--cameras", type=int, default=3)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = parser.parse_args()
    walks = sorted(args.runs.glob(f"*_{args.cameras}cams"))
    walks = [w for w in walks if (w / "sequence.toml").exists()]
    if not walks:
        raise SystemExit(f"no rendered walks in {args.runs}: run "
                         f"experiments/endeffector_experiment.py --out {args.runs} first")
    names = [w.name.removesuffix(f"_{args.cameras}cams") for w in walks]
    print(f"{'variant':>28} " + " ".join(f"{n:>7}" for n in names) + f" {'mean':>7}")
    for variant in args.variants:
        errors = []
        for walk, name in zip(walks, names, strict=True):
            prior = args.runs / f"prior_without_{name.split('_')[0]}.npz"
            config = from_dict(TrackConfig, {"method": "ee", "prior": str(prior),
                                             "endeffectors": VARIANTS[variant]})
            with SequenceFolder.open(walk) as seq:
                result = track(seq, config)
                gt = seq.groundtruth
                frames = result.frames[1:]
                errors.append(summarise(result.joints[1:], gt.joints[frames],
                                        gt.valid[frames]).mean_error_mm)
        print(f"{variant:>28} " + " ".join(f"{e:>7.1f}" for e in errors)
              + f" {np.mean(errors):>7.1f}", flush=True)


if __name__ == "__main__":
    main()
