#!/usr/bin/env bash
# The GPU checks of the CUDA backend, in one run on a machine with an NVIDIA GPU:
#
#     bash benchmarks/device_check.sh [OUT_DIR]        (default: $OUT, else device_check_out)
#
# 1. the GPU, the driver and the numba / numba-cuda versions (gpu.txt);
# 2. tests/observation/image/test_cuda_backend.py without its simulator test (which runs anywhere, in CI): on a
#    GPU, its values against the CPU kernels' and the start-up check (tests.log);
# 3. benchmarks/bench_cuda.py at its full sizes: the kernels on the GPU against the CPU, what
#    stays on the CPU, and the tracker at 4 x 1920x1080 (bench.log; docs/performance.md takes its
#    tables).
#
# eetrack is used from this checkout (PYTHONPATH=src) with the Python on PATH, so that the script
# also runs where nothing can be installed, given numpy, SciPy, OpenCV, Matplotlib, tqdm,
# threadpoolctl, numba, numba-cuda and pytest (dask and ezc3d are not needed here). Each step has
# a time limit (together 9 minutes, under a device call's 10), so that a hang in one still leaves
# the logs of the others; numba compiles the kernels on the first run (minutes on a fresh
# machine) and caches them for the steps after it. The output is flushed line by line, so a run
# stopped from outside leaves what it printed. The exit status is 0 only when a GPU was usable
# and both steps passed.
set -u
out=${1:-${OUT:-device_check_out}}
mkdir -p "$out" && out=$(cd "$out" && pwd) || exit 2
cd "$(dirname "${BASH_SOURCE[0]}")/.." || exit 2  # the checkout's root
python=$(command -v python3 || command -v python) || { echo "device_check: no Python on PATH"; exit 2; }
export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1

{
    if command -v nvidia-smi >/dev/null; then
        nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
    else
        echo "nvidia-smi: not found"
    fi
    "$python" -c "import numba; print('numba', numba.__version__)"
    "$python" -c "import numba_cuda; print('numba-cuda', numba_cuda.__version__)" \
        || echo "numba-cuda: not installed"
} 2>&1 | tee "$out/gpu.txt"
problem=$("$python" -c "import eetrack.observation.image.cuda_backend as b; print(b.cuda_problem() or '')" 2>&1)
echo "GPU: ${problem:-usable}" | tee -a "$out/gpu.txt"

timeout 180 "$python" -m pytest -q -rs -p no:cacheprovider -k "not simulated" \
    tests/observation/image/test_cuda_backend.py 2>&1 | tee "$out/tests.log"
tests=${PIPESTATUS[0]}
timeout 360 "$python" benchmarks/bench_cuda.py 2>&1 | tee "$out/bench.log"
bench=${PIPESTATUS[0]}
echo "device_check: tests exit $tests, benchmark exit $bench (124: stopped at its time limit)"
if [ -n "$problem" ]; then
    echo "device_check: no usable GPU, so the GPU steps were skipped"
    exit 1
fi
[ "$tests" -eq 0 ] && [ "$bench" -eq 0 ]
