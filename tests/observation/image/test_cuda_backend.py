"""The CUDA backend of the likelihood: configuration, limits, PTX, and the GPU's values.

The GPU kernels run the per-view functions that the CPU kernels also run (and every CPU test
checks). Here: the kernels compile for the GPU (NVIDIA's compiler from the ``numba-cuda[cu12]``
wheels; no GPU needed); they run in numba-cuda's simulator, as launched by the tracker, and give
the CPU's values to the bit (no GPU needed either); and, on a machine with a GPU, their values
equal the CPU kernels' up to the GPU's rounding.
"""

import os
import re
import subprocess
import sys
from importlib import util
from pathlib import Path

import numpy as np
import pytest

from eetrack.cli import main
from eetrack.geometry.body import PART_NAMES, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.projection import (
    camera_arrays,
    default_template,
    part_ends,
    project_parts,
    project_view,
)
from eetrack.inference.tracker import TrackConfig, check_backend, track
from eetrack.observation.image.chamfer import ChamferConfig, chamfer_errors
from eetrack.observation.image.cuda_backend import (
    MAX_EDGE_POINTS,
    MAX_FOREGROUND_POINTS,
    MAX_SAMPLES,
    chamfer_errors_cuda,
    check_sizes,
    cuda_problem,
    self_check,
    silhouette_errors_cuda,
)
from eetrack.observation.image.features import distance_map
from eetrack.observation.image.silhouette import (
    SilhouetteConfig,
    interior_template,
    silhouette_errors,
)
from tests.observation.image.test_chamfer import (
    MAX_D,
    OBSERVED,
    RADII,
    SHAPE,
    edge_points_for,
    project,
    rendered_edges,
    ring_cameras,
)

NO_NUMBA_CUDA = util.find_spec("numba_cuda") is None
PROBLEM = cuda_problem()

#: compiles both kernels for compute capability 8.0 and prints their PTX, each followed by a
#: line "=". numba-cuda asks the driver for the compute capability of every device function
#: that a kernel calls (here the CPU kernels' own functions); without a driver, the script
#: gives it the target's.
PTX_SCRIPT = """
import sys
import numpy as np
import numba
from numba import cuda

class Target:
    compute_capability = (8, 0)

sys.modules[cuda.__name__ + ".dispatcher"].get_current_device = lambda: Target()

from eetrack.geometry.body import N_DOF, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.projection import default_template, project_parts
from eetrack.geometry.projection import camera_arrays, part_ends
from eetrack.observation.image import cuda_backend
from eetrack.observation.image.chamfer import frame_arguments
from eetrack.observation.image.silhouette import interior_arguments, interior_template

shape = BodyShape()
cams = [Camera.look_at("c", (64, 48), 50.0, [4.0, 0.0, 1.3], [0.0, 0.0, 0.9])]
radii = shape.radii_array()
poses = (part_ends(forward_kinematics(np.zeros((2, N_DOF)), shape), radii), *camera_arrays(cams),
         radii)
points = [np.zeros((3, 2))]
chamfer = (*poses, *frame_arguments(default_template(), np.zeros((1, 48, 64), np.float32),
                                    points, 25.0, 10.0, None, 10))
silhouette = (*poses, *interior_arguments(interior_template(), np.zeros((1, 48, 64), bool),
                                          points))
for kernel, args in ((cuda_backend._chamfer_cuda, chamfer),
                     (cuda_backend._silhouette_cuda, silhouette)):
    sig = numba.types.void(*[numba.typeof(a) for a in args], numba.typeof(np.empty((2, 1))))
    print(cuda.compile_ptx(kernel.py_func, sig, cc=(8, 0))[0])
    print("=")
"""

#: runs the CUDA kernels in numba-cuda's simulator (``NUMBA_ENABLE_CUDASIM=1``, set by the
#: caller; one Python thread per CUDA thread, no GPU; :mod:`cuda_simulator`) with numba's bounds
#: checks on, and prints one line per check. The simulated threads run the CPU's compiled
#: per-view functions, so every value must equal the CPU kernels' to the bit: what is tested is
#: all the rest, the kernels as launched (thread layout, per-thread projection, buffers, argument
#: order) and the host side (cone ends, cameras, copies, the frame's image cache, the tracker's
#: GPU path).
SIMULATOR_SCRIPT = """
import sys
import numba
import numpy as np

sys.path.insert(0, sys.argv[1])
from tests.cuda_simulator import hand_over_arrays
hand_over_arrays()
from tests.observation.image.test_cuda_backend import gpu_and_cpu_values
from eetrack.inference.tracker import TrackConfig, check_backend, track
from eetrack.io.sequence import SequenceFolder
from eetrack.observation.image import cuda_backend
from eetrack.observation.image.chamfer import ChamferConfig
from eetrack.observation.image.features import FeatureConfig

assert cuda_backend.cuda_problem() is None and numba.config.BOUNDSCHECK
for name, gpu, cpu in gpu_and_cpu_values(200):
    print(name, "equal" if np.array_equal(gpu, cpu) else np.abs(gpu - cpu).max())
check_backend(TrackConfig(chamfer=ChamferConfig(backend="cuda")))  # raises if the start-up
print("start-up check passed")  # check fails; it launches both kernels, once per process:
launched = []  # counted from here, only the tracking's launches
launch = cuda_backend._launch
def counted(kernel, *args):
    launched.append(kernel)
    return launch(kernel, *args)
cuda_backend._launch = counted
sequence = SequenceFolder.open(sys.argv[2])
for method in ("apf", "ee"):
    runs = [track(sequence, TrackConfig(method=method, particles=30, layers=2, seed=4,
                                        features=FeatureConfig(foreground="median"),
                                        chamfer=ChamferConfig(backend=backend)), range(3))
            for backend in ("cpu", "cuda")]  # both terms: the silhouette needs a foreground
    kernels = sorted({k.__name__ for k in launched})
    same = np.array_equal(runs[0].joints, runs[1].joints)
    print(method, "equal" if same else "differ", " ".join(kernels))
    launched.clear()
"""


def test_backend_is_checked():
    assert ChamferConfig(backend="cuda").backend == "cuda"
    with pytest.raises(ValueError, match="backend must be one of"):
        ChamferConfig(backend="gpu")


def test_defaults_fit_the_kernel_and_larger_settings_are_refused():
    check_sizes(default_template(1.0).n_points, len(PART_NAMES), ChamferConfig().edge_points)
    assert default_template(1.0).n_points <= MAX_SAMPLES
    with pytest.raises(ValueError, match=r"at most 512 edge points.*\[chamfer\] edge_points"):
        check_sizes(100, 10, MAX_EDGE_POINTS + 1)
    with pytest.raises(ValueError, match="contour_density"):
        check_sizes(default_template(2.0).n_points, 10, 80)
    with pytest.raises(ValueError, match=r"\[silhouette\] foreground_points"):
        check_sizes(100, 10, 80, MAX_FOREGROUND_POINTS + 1)
    config = TrackConfig(chamfer=ChamferConfig(backend="cuda"),
                         silhouette=SilhouetteConfig(foreground_points=MAX_FOREGROUND_POINTS))
    check_sizes(default_template(config.contour_density).n_points, len(PART_NAMES),
                config.chamfer.edge_points, config.silhouette.foreground_points)
    with pytest.raises(ValueError, match="bodies of 10 parts"):
        check_sizes(100, 11, 80)
    check_backend(TrackConfig(chamfer=ChamferConfig(edge_points=5000)))  # cpu: no limit


def on_cpu(errors):
    """``errors`` of the CPU with the GPU functions' signature (poses as joints and cameras)."""
    def evaluate(joints, radius_m, cameras, *rest):
        return errors(project_parts(joints, radius_m, cameras), *rest)
    return evaluate


def test_start_up_check_passes_the_cpu_kernels_and_catches_others():
    chamfer, silhouette = on_cpu(chamfer_errors), on_cpu(silhouette_errors)
    assert self_check(chamfer, silhouette) is None
    shifted = self_check(lambda *a: chamfer(*a) + 0.6, silhouette)
    assert "eq. (4) differs from the CPU's by 0.6" in shifted
    wrong = self_check(chamfer, lambda *a: 1.0 - silhouette(*a))
    assert "silhouette term differs" in wrong

    def failing(*args):
        raise RuntimeError("CUDA_ERROR_LAUNCH_FAILED\nsecond line")

    assert self_check(failing, silhouette) == (
        "the GPU kernels failed (RuntimeError: CUDA_ERROR_LAUNCH_FAILED")


def test_per_view_projection_equals_project_parts():
    """The GPU threads' projection (one pose, one camera) gives project_parts' bits."""
    rng = np.random.default_rng(5)
    cams = ring_cameras()
    cams[1] = Camera(cams[1].name, cams[1].size, cams[1].K, R=cams[1].R, t=cams[1].t,
                     dist=[0.1, -0.05, 0.001, -0.002, 0.01])
    particles = np.repeat(OBSERVED[None], 6, axis=0)
    particles[:, 6:] += rng.normal(scale=0.3, size=particles[:, 6:].shape)
    particles[-1, :3] = cams[2].centre  # a pose at a camera: ends at depth ~0
    joints = forward_kinematics(particles, SHAPE)
    proj = project_parts(joints, RADII, cams)
    ends = part_ends(joints, RADII)
    R, t, dist, K, focal = camera_arrays(cams)
    S = len(PART_NAMES)
    for p in range(len(particles)):
        for c in range(len(cams)):
            centres, depth, rho = np.empty((S, 2, 2)), np.empty((S, 2)), np.empty((S, 2))
            project_view(ends, p, R[c], t[c], dist[c], K[c], focal[c], RADII, centres, depth,
                         rho)
            np.testing.assert_array_equal(centres, proj.centres[p, c])
            np.testing.assert_array_equal(depth, proj.depth[p, c])
            np.testing.assert_array_equal(rho, proj.radius_px[p, c])


@pytest.mark.skipif(PROBLEM is None, reason="a CUDA GPU is usable here")
def test_track_refuses_cuda_before_any_work_without_a_gpu(small_sequence, tmp_path, capsys):
    config = TrackConfig(chamfer=ChamferConfig(backend="cuda"))
    # the sequence is not even opened: None would fail at its first use
    with pytest.raises(ValueError, match=r'backend = "cuda": .*use backend = "cpu"'):
        track(None, config, range(5))
    toml = tmp_path / "cuda.toml"
    toml.write_text('[chamfer]\nbackend = "cuda"\n')
    # --init auto would detect keypoints first (MediaPipe, or an error without it): the
    # backend is refused before that, and before any output
    out = tmp_path / "run"
    assert main(["track", str(small_sequence), "--out", str(out), "--config", str(toml),
                 "--init", "auto"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'error: [chamfer] backend = "cuda": ' in err[0], err
    assert not out.exists() and not list(tmp_path.glob(".*"))
    # a batch on local workers: refused before any trial starts
    assert main(["batch", str(small_sequence), "--out", str(out), "--configs", str(toml)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'eetrack batch: error: [chamfer] backend = "cuda": ' in err[0], err
    assert not out.exists()


@pytest.mark.skipif(NO_NUMBA_CUDA, reason='numba-cuda is not installed (pip install ".[cuda]")')
def test_kernels_compile_to_ptx():
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}  # real compiler
    run = subprocess.run([sys.executable, "-c", PTX_SCRIPT], capture_output=True, text=True,
                         timeout=600, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    chamfer, silhouette, rest = run.stdout.split("\n=\n")
    assert rest.strip() == ""
    # the per-thread buffers, in bytes: eq. (4)'s about 42 KB, the silhouette's a table and a
    # flag per foreground point (CUDA allows 512 KB a thread)
    for ptx, name, low, high in ((chamfer, "_chamfer_cuda", 30_000, 64_000),
                                 (silhouette, "_silhouette_cuda", 2_000, 4_000)):
        assert len(re.findall(rf"\.visible \.entry \w*{name}", ptx)) == 1
        assert ".extern .func" not in ptx  # everything resolved, no call left to a CPU symbol
        depot = re.search(r"__local_depot\d+\[(\d+)\]", ptx)
        assert depot is not None and low < int(depot.group(1)) < high, depot


@pytest.mark.skipif(PROBLEM is not None, reason=str(PROBLEM))
def test_gpu_passes_the_start_up_check():
    assert self_check() is None
    config = TrackConfig(chamfer=ChamferConfig(backend="cuda", edge_points=5000))
    with pytest.raises(ValueError, match=r'^\[chamfer\] backend = "cuda": .*at most 512 edge'):
        check_backend(config)


def gpu_and_cpu_values(n_particles: int = 700) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(term, GPU values, CPU values) of eq. (4) (all parts, then the forearms) and the
    silhouette term, on rendered edges with clutter and particles around the pose."""
    rng = np.random.default_rng(3)
    cams = ring_cameras(size=(320, 240), focal=275.0)
    template = default_template()
    edges = rendered_edges(OBSERVED, cams, rng)
    distance = np.stack([distance_map(e, MAX_D) for e in edges])
    edge_points = edge_points_for(edges, OBSERVED, cams, template)
    particles = np.repeat(OBSERVED[None], n_particles, axis=0)
    particles[:, 6:] += rng.normal(scale=0.15, size=particles[:, 6:].shape)
    particles[:, :3] += rng.normal(scale=0.05, size=(n_particles, 3))
    particles[-1, 0] = 30.0  # far away: outside some views, behind others
    proj = project(particles, cams)
    joints = forward_kinematics(particles, SHAPE)
    limbs = np.zeros(len(PART_NAMES))
    limbs[[3, 5]] = 1.0
    values = []
    for name, parts in (("eq. (4)", None), ("eq. (4), forearms", limbs)):
        values.append((name, chamfer_errors_cuda(joints, RADII, cams, template, distance,
                                                 edge_points, MAX_D, 10.0, parts),
                       chamfer_errors(proj, template, distance, edge_points, MAX_D, 10.0,
                                      parts)))
    foreground = np.stack([e > 0 for e in edges])  # any mask will do
    fg_points = edge_points_for(edges, OBSERVED, cams, template, n=120)
    values.append(("silhouette", silhouette_errors_cuda(joints, RADII, cams, interior_template(),
                                                        foreground, fg_points),
                   silhouette_errors(proj, interior_template(), foreground, fg_points)))
    for name, gpu, cpu in values:  # the problem tests something
        assert gpu.shape == cpu.shape and np.ptp(cpu) > (0.05 if name == "silhouette" else 2.0)
    return values


@pytest.mark.skipif(PROBLEM is not None, reason=str(PROBLEM))
def test_gpu_values_equal_the_cpu_kernel():
    for name, gpu, cpu in gpu_and_cpu_values():
        diff = np.abs(gpu - cpu)
        if name == "silhouette":
            assert np.mean(diff < 1e-12) > 0.99
        else:  # fused multiply-adds on the GPU can flip a sample's visibility at a boundary
            assert np.mean(diff < 1e-9) > 0.99 and diff.max() < 1.0, diff.max()


@pytest.mark.skipif(NO_NUMBA_CUDA, reason='numba-cuda is not installed (pip install ".[cuda]")')
def test_kernels_as_simulated_give_the_cpu_values_and_tracks(small_sequence, tmp_path):
    # bounds checks need code compiled with them: a cache of its own (the project's cache
    # holds code without them, which numba would load)
    env = {**os.environ, "NUMBA_ENABLE_CUDASIM": "1", "NUMBA_BOUNDSCHECK": "1",
           "NUMBA_CACHE_DIR": str(tmp_path / "numba_cache")}
    root = Path(__file__).resolve().parents[3]
    run = subprocess.run([sys.executable, "-c", SIMULATOR_SCRIPT, str(root), str(small_sequence)],
                         capture_output=True, text=True, timeout=900,
                         env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.splitlines() == [
        "eq. (4) equal", "eq. (4), forearms equal", "silhouette equal", "start-up check passed",
        "apf equal _chamfer_cuda _silhouette_cuda", "ee equal _chamfer_cuda _silhouette_cuda"]
