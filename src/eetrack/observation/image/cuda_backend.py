"""The image likelihood on an NVIDIA GPU (``[chamfer] backend = "cuda"``).

Eq. (4) and the silhouette term of the pose filter, one CUDA thread per particle and camera,
from the poses' cone ends: each thread projects its pose's cones into its camera
(:func:`eetrack.geometry.projection.project_view`) and runs the function that the CPU kernel
runs for one camera view (:func:`eetrack.observation.image.chamfer.view_error`,
:func:`eetrack.observation.image.silhouette.view_silhouette_error`), compiled by numba for the GPU,
with its work buffers in the thread's local memory. There is no second copy of the likelihood
to keep in step: the CPU tests check the arithmetic that the GPU runs, and
``tests/observation/image/test_cuda_backend.py`` compiles these kernels to PTX (with NVIDIA's
compiler from the wheels of ``numba-cuda[cu12]``, no GPU needed), runs them in numba-cuda's
simulator (no GPU either: the kernels as launched, the host side and the tracker's GPU path
give the CPU's values to the bit) and, where a GPU is present, compares their values with the
CPU kernels'. The ``cuda`` extra (``pip install -e ".[cuda]"``) installs the wheels.

Why numba's CUDA target and not CuPy or PyTorch: the likelihood is numba code, written per
view with early outs (occlusion candidates, runs of visible samples, grid cells) that array
operations cannot take without doing the work they skip; numba compiles the same source for
both targets, and needs nothing beyond NVIDIA's own wheels.

Threads are laid out camera-major (``i = c * P + p``), so the threads of a warp score
neighbouring particles in one camera: similar branches, one image.

The GPU's values equal the CPU's up to the GPU's rounding (its compiler fuses multiplications
and additions), so a run on the GPU is reproducible on the GPU but not bit-equal to one on the
CPU.
"""

from __future__ import annotations

from importlib import util

import numpy as np
from numba import cuda, float64, int64
from numba import types as nbtypes

from eetrack.geometry.body import N_DOF, PART_NAMES, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.part_table import TABLE_SIZE
from eetrack.geometry.projection import (
    ContourTemplate,
    camera_arrays,
    contour_points,
    default_template,
    part_ends,
    project_parts,
    project_view,
)
from eetrack.observation.image.chamfer import chamfer_errors, frame_arguments, view_error
from eetrack.observation.image.point_grid import PointGrid
from eetrack.observation.image.silhouette import (
    InteriorTemplate,
    interior_arguments,
    interior_template,
    silhouette_errors,
    view_silhouette_error,
)

__all__ = [
    "MAX_EDGE_POINTS",
    "MAX_FOREGROUND_POINTS",
    "MAX_SAMPLES",
    "chamfer_errors_cuda",
    "check_sizes",
    "cuda_problem",
    "self_check",
    "silhouette_errors_cuda",
]

#: sizes of the per-thread buffers (CUDA's local arrays have sizes fixed at compile time)
MAX_SAMPLES = 256  # contour samples of the template (the default has 152)
N_PARTS = len(PART_NAMES)  # the body model's parts: the per-view arrays have exactly these rows
MAX_EDGE_POINTS = 512  # image edge points per camera (``[chamfer] edge_points``, default 80)
MAX_FOREGROUND_POINTS = 512  # ``[silhouette] foreground_points`` (default 120)
THREADS_PER_BLOCK = 128


@cuda.jit(device=True)
def _thread_view(ends, R, t, dist_coef, K, focal, r_m, out, centres, depth, rho):
    """The calling thread's view, pose ``i % P`` in camera ``i // P``, projected.

    Returns ``(p, c)``, or ``(-1, -1)`` for a thread past the P x C views of ``out``.
    """
    i = cuda.grid(1)
    P = out.shape[0]
    if i >= P * out.shape[1]:
        return -1, -1
    c, p = i // P, i % P
    project_view(ends, p, R[c], t[c], dist_coef[c], K[c], focal[c], r_m, centres, depth, rho)
    return p, c


@cuda.jit(cache=True)
def _chamfer_cuda(ends, R, t, dist_coef, K, focal, r_m, part, kind, param, trig, follows,
                  even_sides, groups, members, dist, edge_xy, n_edge, origin, cells, cell_px,
                  start, order, max_d, max_d2, part_weight, out):
    """Eps of eq. (4) of the thread's view (:func:`_thread_view`)."""
    centres = cuda.local.array((N_PARTS, 2, 2), float64)
    depth = cuda.local.array((N_PARTS, 2), float64)
    rho = cuda.local.array((N_PARTS, 2), float64)
    p, c = _thread_view(ends, R, t, dist_coef, K, focal, r_m, out, centres, depth, rho)
    if p < 0:
        return
    table = cuda.local.array((N_PARTS, TABLE_SIZE), float64)
    occluders = cuda.local.array((N_PARTS, N_PARTS), int64)
    n_occluders = cuda.local.array(N_PARTS, int64)
    buf = cuda.local.array((MAX_SAMPLES, 2), float64)
    run_a = cuda.local.array(MAX_SAMPLES, int64)
    run_b = cuda.local.array(MAX_SAMPLES, int64)
    run_line = cuda.local.array(MAX_SAMPLES, nbtypes.boolean)
    run_box = cuda.local.array((MAX_SAMPLES, 4), float64)
    seg = cuda.local.array((MAX_SAMPLES, 5), float64)
    best = cuda.local.array(MAX_EDGE_POINTS, float64)
    xs = cuda.local.array(MAX_SAMPLES, float64)
    ys = cuda.local.array(MAX_SAMPLES, float64)
    zs = cuda.local.array(MAX_SAMPLES, float64)
    keep = cuda.local.array(MAX_SAMPLES, nbtypes.boolean)
    hidden = cuda.local.array(MAX_SAMPLES, nbtypes.boolean)
    work = (table, occluders, n_occluders, buf, run_a, run_b, run_line, run_box, seg, best, xs,
            ys, zs, keep, hidden)
    out[p, c] = view_error((centres, rho, depth, r_m),
                           (part, kind, param, trig, follows, even_sides, groups, members),
                           (edge_xy, n_edge, origin, cells, cell_px, start, order), dist, max_d,
                           max_d2, part_weight, c, work)


@cuda.jit(cache=True)
def _silhouette_cuda(ends, R, t, dist_coef, K, focal, r_m, part, frac, lateral, fg, fg_xy, n_fg,
                     origin, cells, cell_px, start, order, out):
    """Silhouette mismatch of the thread's view (:func:`_thread_view`)."""
    centres = cuda.local.array((N_PARTS, 2, 2), float64)
    depth = cuda.local.array((N_PARTS, 2), float64)
    rho = cuda.local.array((N_PARTS, 2), float64)
    p, c = _thread_view(ends, R, t, dist_coef, K, focal, r_m, out, centres, depth, rho)
    if p < 0:
        return
    table = cuda.local.array((N_PARTS, TABLE_SIZE), float64)
    covered = cuda.local.array(MAX_FOREGROUND_POINTS, nbtypes.boolean)
    out[p, c] = view_silhouette_error((centres, rho, depth, r_m), (part, frac, lateral), fg,
                                      (fg_xy, n_fg, origin, cells, cell_px, start, order), c,
                                      table, covered)


def cuda_problem() -> str | None:
    """Why the CUDA backend cannot run here, or None when a GPU is usable.

    Returns
    -------
    str or None
        One line for the user (numba-cuda missing, no driver, no device).
    """
    if util.find_spec("numba_cuda") is None:  # numba's own CUDA target is deprecated (in
        # numba 0.68 it cannot compile min() of two floats)
        return ('the CUDA backend needs NVIDIA\'s numba-cuda: install the cuda extra '
                '(pip install -e ".[cuda]" in the eetrack folder)')
    try:
        if cuda.is_available():
            return None
    except Exception as exc:  # any failure of the driver means "not usable"
        return f"no usable CUDA GPU ({type(exc).__name__}: {exc})".splitlines()[0]
    return "no usable CUDA GPU: numba finds no CUDA driver or device"


def check_sizes(n_samples: int, n_parts: int, n_edge_points: int,
                n_foreground_points: int = 0) -> None:
    """Raise ValueError when a call does not fit the kernels' per-thread buffers.

    Parameters
    ----------
    n_samples : int
        Contour samples of the template.
    n_parts : int
        Body parts (the kernels' per-view arrays have :data:`N_PARTS` rows).
    n_edge_points, n_foreground_points : int
        The most image edge points and foreground points of a camera.
    """
    for name, value, limit, setting in (
            ("contour samples", n_samples, MAX_SAMPLES, "[chamfer] contour_density"),
            ("edge points per camera", n_edge_points, MAX_EDGE_POINTS, "[chamfer] edge_points"),
            ("foreground points per camera", n_foreground_points, MAX_FOREGROUND_POINTS,
             "[silhouette] foreground_points")):
        if value > limit:
            raise ValueError(f"the CUDA backend takes at most {limit} {name}, got {value} "
                             f"(lower {setting}, or use backend = \"cpu\")")
    if n_parts != N_PARTS:
        raise ValueError(f"the CUDA backend takes bodies of {N_PARTS} parts, got {n_parts}")


class _DeviceImages:
    """The images (distance maps, foreground masks) of the last call, kept on the GPU.

    The pose filter scores every annealing layer against the same frame's images; they are
    copied once per frame (recognised by the array object: features never modify theirs).
    """

    def __init__(self):
        self.host = None
        self.device = None

    def __call__(self, images: np.ndarray):
        if images is not self.host:
            self.device = cuda.to_device(images)
            self.host = images
        return self.device


_DISTANCE_MAPS, _FOREGROUNDS = _DeviceImages(), _DeviceImages()


def _launch(kernel, joints: np.ndarray, radius_m: np.ndarray, cameras: list[Camera],
            rest: tuple, image: np.ndarray, images: _DeviceImages) -> np.ndarray:
    """Run ``kernel`` on the poses' cone ends and ``rest`` into a (P, C) array.

    ``image``, the frame's distance maps or masks among ``rest``, goes through the cache
    ``images``; the other arrays are copied to the GPU.
    """
    radius_m = np.ascontiguousarray(radius_m, dtype=np.float64)
    ends = part_ends(joints, radius_m)
    P, C = ends.shape[0], len(cameras)
    out = cuda.device_array((P, C), dtype=np.float64)
    if P * C == 0:
        return out.copy_to_host()
    device = [images(a) if a is image else (
        cuda.to_device(np.ascontiguousarray(a)) if isinstance(a, np.ndarray) else a)
        for a in (ends, *camera_arrays(cameras), radius_m, *rest)]
    blocks = (P * C + THREADS_PER_BLOCK - 1) // THREADS_PER_BLOCK
    kernel[blocks, THREADS_PER_BLOCK](*device, out)
    return out.copy_to_host()


def chamfer_errors_cuda(joints: np.ndarray, radius_m: np.ndarray, cameras: list[Camera],
                        template: ContourTemplate, distance: np.ndarray,
                        edge_points: list[np.ndarray] | PointGrid, max_distance_px: float,
                        edge_max_distance_px: float | None = None,
                        parts: np.ndarray | None = None) -> np.ndarray:
    """:func:`eetrack.observation.image.chamfer.chamfer_errors` of poses, projected on the GPU.

    Parameters
    ----------
    joints : ndarray of shape (P, 15, 3)
    radius_m : ndarray of shape (S, 2)
    cameras : list of C Camera
        ``project_parts(joints, radius_m, cameras)`` are the poses of ``chamfer_errors``.
    template, distance, edge_points, max_distance_px, edge_max_distance_px, parts
        As in ``chamfer_errors``.

    Returns
    -------
    ndarray of shape (P, C)

    Raises
    ------
    ValueError
        When the template, the body or the edge points exceed the per-thread buffers.
    """
    maps = np.ascontiguousarray(distance, np.float32)  # frame_arguments keeps this object
    rest = frame_arguments(template, maps, edge_points, max_distance_px, edge_max_distance_px,
                           parts, len(radius_m))
    edge_xy = rest[9]  # the grid's points, (C, M, 2)
    check_sizes(template.n_points, len(radius_m), edge_xy.shape[1])
    return _launch(_chamfer_cuda, joints, radius_m, cameras, rest, maps, _DISTANCE_MAPS)


def silhouette_errors_cuda(joints: np.ndarray, radius_m: np.ndarray, cameras: list[Camera],
                           template: InteriorTemplate, foreground: np.ndarray,
                           foreground_points: list[np.ndarray] | PointGrid) -> np.ndarray:
    """The silhouette errors of poses, projected on the GPU.

    :func:`eetrack.observation.image.silhouette.silhouette_errors`, computed on the GPU.

    The poses are given as in :func:`chamfer_errors_cuda`.

    Returns
    -------
    ndarray of shape (P, C)
        In [0, 1].
    """
    masks = np.ascontiguousarray(foreground, np.bool_)  # interior_arguments keeps this object
    rest = interior_arguments(template, masks, foreground_points)
    fg_xy = rest[4]  # the grid's points, (C, M, 2)
    check_sizes(0, len(radius_m), 0, fg_xy.shape[1])
    return _launch(_silhouette_cuda, joints, radius_m, cameras, rest, masks, _FOREGROUNDS)


def self_check(chamfer=None, silhouette=None) -> str | None:
    """Compare the GPU's values with the CPU kernels' on a small fixed problem.

    Run by :func:`eetrack.inference.tracker.track` before it tracks with the GPU, so that a
    kernel that fails to compile or gives other values on the user's GPU (driver, numba-cuda
    version) stops the run in one line instead of tracking with it.

    Parameters
    ----------
    chamfer, silhouette : callable, optional
        The functions checked, with the signatures of :func:`chamfer_errors_cuda` and
        :func:`silhouette_errors_cuda` (the defaults; the tests pass others).

    Returns
    -------
    str or None
        What differs, or None when both agree with the CPU: every view within 0.5 px (eq. 4;
        the GPU's rounding can move a sample across an occlusion boundary) and 0.01 (the
        silhouette mismatch).
    """
    chamfer = chamfer or chamfer_errors_cuda
    silhouette = silhouette or silhouette_errors_cuda
    rng = np.random.default_rng(0)
    shape = BodyShape()
    cameras = [Camera.look_at(f"c{k}", (160, 120), 140.0, [4 * np.cos(a), 4 * np.sin(a), 1.3],
                              [0.0, 0.0, 0.9]) for k, a in enumerate((0.3, 1.9))]
    poses = np.zeros((16, N_DOF))
    poses[:, 2] = 0.9
    poses[:, 6:] = rng.normal(scale=0.3, size=(16, N_DOF - 6))
    joints, radii = forward_kinematics(poses, shape), shape.radii_array()
    proj = project_parts(joints, radii, cameras)
    template, interior = default_template(), interior_template()
    xy, visible = contour_points(proj, template)
    points = [xy[0, c][visible[0, c]][::3] + rng.normal(scale=3.0, size=(1, 2))
              for c in range(len(cameras))]
    distance = rng.uniform(0.0, 25.0, size=(len(cameras), 120, 160)).astype(np.float32)
    foreground = distance < 8.0
    try:
        eps = (chamfer(joints, radii, cameras, template, distance, points, 25.0, 10.0),
               chamfer_errors(proj, template, distance, points, 25.0, 10.0))
        mismatch = (silhouette(joints, radii, cameras, interior, foreground, points),
                    silhouette_errors(proj, interior, foreground, points))
    except Exception as exc:  # a kernel that cannot run on this GPU
        return f"the GPU kernels failed ({type(exc).__name__}: {exc})".splitlines()[0]
    for name, (gpu, cpu), tolerance in (("eq. (4)", eps, 0.5),
                                        ("silhouette term", mismatch, 0.01)):
        worst = float(np.max(np.abs(gpu - cpu))) if gpu.shape == cpu.shape else np.inf
        if not worst <= tolerance:
            return (f"the GPU's {name} differs from the CPU's by {worst:.3g} on the start-up "
                    f"check (at most {tolerance} allowed)")
    return None
