"""Peak memory of long runs: does it grow with the sequence length?

    python benchmarks/memory_long_run.py [--frames 100 300 1000] [--method apf] [--particles 200]
                                         [--data DIR]

Renders one synthetic walk of the longest length with 4 cameras at 640x480 (the subject walks a
circle, so it stays in view; about 0.5 s and 2 MB per frame, kept in ``--data`` when given), then
tracks its first N frames for every N, each in a fresh process, and prints the peak resident
memory of that process (``ru_maxrss``) and the peak of the Python and NumPy allocations
(``tracemalloc``). Frames are decoded on demand and only the last few frames' features are
cached, so both peaks should be the same for every N.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, tracemalloc
from eetrack.inference.tracker import TrackConfig, track
from eetrack.io.sequence import SequenceFolder
args = json.loads(sys.argv[1])
seq = SequenceFolder.open(args["sequence"])
config = TrackConfig(method=args["method"], particles=args["particles"])
tracemalloc.start()
result = track(seq, config, range(args["frames"]))
traced = tracemalloc.get_traced_memory()[1]
print("RESULT " + json.dumps({
    "frames": len(result.frames), "seconds_per_frame": float(result.seconds_per_frame.mean()),
    "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "traced_peak_mib": traced / 2**20}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", nargs="+", type=int, default=[100, 300, 1000])
    parser.add_argument("--method", default="apf")
    parser.add_argument("--particles", type=int, default=200)
    parser.add_argument("--data", help="keep the rendered sequence here")
    args = parser.parse_args()
    from eetrack.synthetic.sequences import synthesize

    with tempfile.TemporaryDirectory() as tmp:
        longest = max(args.frames)
        path = Path(args.data or tmp) / f"walk_4cams_{longest}"
        if not path.exists():
            synthesize(path, n_frames=longest, n_cameras=4, seed=11, progress=True)
        rows = []
        for n in sorted(args.frames):
            child = {"sequence": str(path), "method": args.method,
                     "particles": args.particles, "frames": n}
            done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(child)],
                                  capture_output=True, text=True, check=False)
            lines = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
            if done.returncode != 0 or not lines:
                raise SystemExit(f"run of {n} frames failed:\n{done.stderr[-3000:]}")
            rows.append(json.loads(lines[-1][len("RESULT "):]))
    print(f"\nPeak memory, {args.method} with {args.particles} particles, 4 cameras at 640x480")
    print("| frames tracked | s/frame | peak RSS MiB | peak traced allocations MiB |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['frames']} | {r['seconds_per_frame']:.3f} | {r['peak_rss_mib']:.0f} | "
              f"{r['traced_peak_mib']:.1f} |")


if __name__ == "__main__":
    main()
