"""Time offsets of unsynchronised cameras from the person's 2D keypoints and the calibration.

Convention (docs/sync.md): camera c's frame k is the same instant as the reference camera's
(the first camera's) frame ``k + o_c``; a camera started d frames late has ``o_c = +d``.

Per pair of cameras (i, j) the relative offset ``d = o_j - o_i`` is the one at which the two
views' keypoints agree with the calibration's epipolar geometry. Camera i's keypoints at its
frame t are paired with camera j's at its own time ``t - d``, interpolated linearly between
frames, and scored by the Sampson distance of the calibrated essential matrix
``E = [t_ij]x R_ij`` (``x_j^T E x_i = 0`` for undistorted normalised points, in pixels through
the focal length) under a Cauchy loss ``log(1 + (e / s)^2)``, averaged over the joints and frames
both views see:

1. coarse: every whole offset ``|d| <= max_offset``;
2. fine: a grid of :data:`FINE_STEP` frames within 1.5 frames of the coarse minimum, the minimum
   refined by a parabola through its neighbours;
3. uncertainty: the same minimum under a Bayesian block bootstrap of the frames (exponential
   weights per block of :data:`BLOCK_FRAMES`; the standard deviation of :data:`BOOTSTRAP` draws).

A pair is used when both views share at least :data:`MIN_SHARED` confident joint detections at
the offset found, the cost rises by at least :data:`MIN_CONTRAST` a frame away (there is motion
to see) and the bootstrap puts the pair's offset within :data:`MAX_PAIR_SIGMA`. The offsets of
all cameras are then the weighted least-squares solution of ``o_j - o_i = d_ij`` over the used
pairs with ``o_ref = 0``, and the uncertainty of each is its standard deviation there.
Unlike a cross-correlation of the keypoints' vertical speed
(which needs no calibration and gives whole frames), the epipolar cost uses the calibration and
every direction of motion, and resolves fractions of a frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from eetrack.geometry.body import J
from eetrack.geometry.cameras import Camera
from eetrack.io.frame_sources import own_frames
from eetrack.io.keypoints import Keypoints2D, to_joints15
from eetrack.observation.keypoints.triangulation import MIN_CONFIDENCE, SWAPS

__all__ = ["SyncError", "SyncResult", "estimate_offsets", "pair_cost", "subject_joints"]

#: scale of the Cauchy loss of the Sampson distance, pixels
LOSS_SCALE_PX = 3.0
#: standard deviation of the temporal smoothing of the keypoint tracks, frames
SMOOTHING_FRAMES = 1.5
#: step of the fine offset grid, frames
FINE_STEP = 0.02
#: bootstrap resamples, and the frames of one resampled block
BOOTSTRAP, BLOCK_FRAMES = 40, 10
#: fewest joint detections two views must share at the offset found
MIN_SHARED = 100
#: least rise of the mean loss one frame away from the minimum (no motion: no information)
MIN_CONTRAST = 0.005
#: the largest bootstrap uncertainty of a pair that is used, frames
MAX_PAIR_SIGMA = 0.5
#: an uncertainty is never taken below this, frames (the weights of the combination)
MIN_SIGMA = 0.02


#: the joints of the arms and of the legs, whose left/right labels may be swapped
_SIDES = tuple(np.array([J[f"{side}_{part}"] for side in "lr" for part in parts])
               for parts in (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle")))


class SyncError(ValueError):
    """Keypoints that cannot synchronise the cameras; the message names the cameras and why."""


@dataclass(frozen=True)
class SyncResult:
    """Per-camera time offsets, in the first camera's frames.

    Attributes
    ----------
    camera_names : tuple of str
    offsets : ndarray of shape (C,)
        Frames; 0 for the first camera.
    uncertainty : ndarray of shape (C,)
        Standard deviation of each offset, frames (0 for the first camera).
    pairs : dict
        Per used pair ``"A-B"``: its offset ``o_B - o_A``, uncertainty, shared detections and
        the residual of the combined solution, frames.
    """

    camera_names: tuple[str, ...]
    offsets: np.ndarray
    uncertainty: np.ndarray
    pairs: dict


# ------------------------------------------------------------------------------------ inputs
def subject_joints(keypoints: Keypoints2D) -> tuple[np.ndarray, np.ndarray]:
    """Per image the most confident person's 15 joints, those below ``MIN_CONFIDENCE`` absent.

    Returns
    -------
    xy : ndarray of shape (T, C, 15, 2)
        Pixels, NaN where absent.
    confidence : ndarray of shape (T, C, 15)
        0 where absent.
    """
    xy, confidence = to_joints15(keypoints.most_confident_person())
    xy, confidence = xy[:, :, 0], confidence[:, :, 0]
    seen = (confidence >= MIN_CONFIDENCE) & np.isfinite(xy).all(axis=-1)
    return np.where(seen[..., None], xy, np.nan), np.where(seen, confidence, 0.0)


def _normalised(keypoints: Keypoints2D, cameras: list[Camera]) -> np.ndarray:
    """The subject's joints as undistorted normalised points, smoothed, NaN where absent.

    Returns
    -------
    ndarray of shape (T, C, 15, 2)
    """
    xy, _ = subject_joints(keypoints)
    out = np.full(xy.shape, np.nan)
    for c, cam in enumerate(cameras):
        seen = np.isfinite(xy[:, c]).all(axis=-1)
        if seen.any():
            out[:, c][seen] = cam.undistort_pixels(xy[:, c][seen])
    return _smoothed(out)


def _smoothed(x: np.ndarray) -> np.ndarray:
    """Tracks (T, ...) smoothed over time by a Gaussian of :data:`SMOOTHING_FRAMES`, gaps kept.

    Interpolating between two frames averages their noise: unsmoothed, the epipolar cost would
    be lower at half frames than at whole ones and pull the offsets towards halves.
    """
    seen = np.isfinite(x)
    weight = gaussian_filter1d(seen.astype(np.float64), SMOOTHING_FRAMES, axis=0,
                               mode="constant")
    total = gaussian_filter1d(np.where(seen, x, 0.0), SMOOTHING_FRAMES, axis=0, mode="constant")
    return np.where(seen, total / np.maximum(weight, 1e-12), np.nan)


def _essential(a: Camera, b: Camera) -> np.ndarray:
    """E with ``x_b^T E x_a = 0`` for normalised points of cameras a and b."""
    R = b.R @ a.R.T
    t = b.t - R @ a.t
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    return tx @ R


def _sampson_px(E: np.ndarray, xa: np.ndarray, xb: np.ndarray, focal_px: float) -> np.ndarray:
    """Sampson distances of point pairs (..., 2), pixels."""
    ha = np.concatenate([xa, np.ones((*xa.shape[:-1], 1))], axis=-1)
    hb = np.concatenate([xb, np.ones((*xb.shape[:-1], 1))], axis=-1)
    Ea, Eb = ha @ E.T, hb @ E
    num = np.einsum("...i,...i->...", hb, Ea)
    den = Ea[..., 0] ** 2 + Ea[..., 1] ** 2 + Eb[..., 0] ** 2 + Eb[..., 1] ** 2
    return focal_px * np.abs(num) / np.sqrt(np.maximum(den, 1e-30))


def pair_cost(xa: np.ndarray, xb: np.ndarray, E: np.ndarray, focal_px: float, offset: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """Per frame of camera a, the summed loss and count of its joints paired with camera b's.

    Camera b's joints are taken at its own time ``t - offset`` (linear interpolation,
    :func:`eetrack.io.frame_sources.own_frames`). Detectors confuse left and right (seen from
    behind, most often): per frame, the arms and the legs of camera b are each taken with the
    labels, as detected or swapped, that fit camera a's better.

    Parameters
    ----------
    xa, xb : ndarray of shape (T, 15, 2)
        Normalised undistorted points, NaN where absent.
    E : ndarray of shape (3, 3)
    focal_px : float
    offset : float
        ``o_b - o_a``, frames.

    Returns
    -------
    loss : ndarray of shape (T,)
        Sum over the joints seen in both of ``log(1 + (e / LOSS_SCALE_PX)^2)``.
    count : ndarray of shape (T,)
        How many joints that is.
    """
    T = xa.shape[0]
    lo, hi, w, inside = own_frames(np.arange(T), offset, T)
    wk = w[:, None, None]
    moved = (1 - wk) * xb[lo] + wk * xb[hi]
    options = []
    for labels in (np.arange(xa.shape[1]), SWAPS["all"]):
        other = moved[:, labels]
        seen = inside[:, None] & np.isfinite(xa).all(axis=-1) & np.isfinite(other).all(axis=-1)
        e = _sampson_px(E, np.where(seen[..., None], xa, 0.0),
                        np.where(seen[..., None], other, 0.0), focal_px)
        options.append((np.where(seen, np.log1p((e / LOSS_SCALE_PX) ** 2), 0.0),
                        seen.astype(np.float64)))
    (loss, count), (swapped_loss, swapped_count) = options
    for group in _SIDES:
        mean = loss[:, group].sum(axis=1) / np.maximum(count[:, group].sum(axis=1), 1)
        other = swapped_loss[:, group].sum(axis=1) / np.maximum(
            swapped_count[:, group].sum(axis=1), 1)
        better = (other < mean) & (swapped_count[:, group].sum(axis=1)
                                   >= count[:, group].sum(axis=1))
        loss[np.ix_(better, group)] = swapped_loss[np.ix_(better, group)]
        count[np.ix_(better, group)] = swapped_count[np.ix_(better, group)]
    return loss.sum(axis=1), count.sum(axis=1)


# -------------------------------------------------------------------------------------- pairs
@dataclass(frozen=True)
class _Pair:
    offset: float
    sigma: float
    shared: int
    contrast: float


def _parabola_min(grid: np.ndarray, cost: np.ndarray) -> float:
    """The minimum of ``cost`` on an even ``grid``, refined by a parabola through neighbours."""
    k = int(np.nanargmin(cost))
    if 0 < k < len(grid) - 1 and np.isfinite(cost[k - 1:k + 2]).all():
        a, b, c = cost[k - 1:k + 2]
        curvature = a - 2 * b + c
        if curvature > 0:
            return float(grid[k] + 0.5 * (a - c) / curvature * (grid[1] - grid[0]))
    return float(grid[k])


def _pair(xa, xb, E, focal_px, max_offset: int, rng: np.random.Generator) -> _Pair:
    """The offset ``o_b - o_a`` of one camera pair (module docstring, steps 1-3)."""
    T = xa.shape[0]

    def mean_cost(offset: float) -> tuple[float, float]:
        loss, count = pair_cost(xa, xb, E, focal_px, offset)
        n = count.sum()
        return (loss.sum() / n if n >= MIN_SHARED else np.inf), n

    coarse = np.arange(-max_offset, max_offset + 1)
    costs = np.array([mean_cost(d)[0] for d in coarse])
    if not np.isfinite(costs).any():
        shared = max(mean_cost(d)[1] for d in coarse)
        return _Pair(np.nan, np.inf, int(shared), 0.0)
    d0 = int(coarse[np.argmin(costs)])
    grid = d0 + np.arange(-1.5, 1.5 + FINE_STEP / 2, FINE_STEP)
    sums, counts = (np.array(v) for v in zip(*(pair_cost(xa, xb, E, focal_px, d)
                                               for d in grid), strict=True))  # (G, T) each
    fine = np.where(counts.sum(axis=1) >= MIN_SHARED,
                    sums.sum(axis=1) / np.maximum(counts.sum(axis=1), 1), np.nan)
    best = _parabola_min(grid, fine)
    at_best, shared = mean_cost(best)
    contrast = min(mean_cost(best - 1)[0], mean_cost(best + 1)[0]) - at_best
    blocks = np.arange(T) // BLOCK_FRAMES
    draws = []
    for _ in range(BOOTSTRAP):
        weight = rng.exponential(1.0, blocks.max() + 1)[blocks]  # Bayesian bootstrap
        n = counts @ weight
        draws.append(_parabola_min(grid, np.where(n > 0, (sums @ weight) / np.maximum(n, 1e-12),
                                                  np.nan)))
    return _Pair(best, max(float(np.std(draws)), MIN_SIGMA), int(shared), float(contrast))


# ------------------------------------------------------------------------------------ combine
def _combine(pairs: dict[tuple[int, int], _Pair], n_cameras: int
             ) -> tuple[np.ndarray, np.ndarray, dict[tuple[int, int], float]]:
    """Offsets with ``o_0 = 0`` from ``o_j - o_i = d_ij`` (weighted least squares)."""
    rows, values, weights = [], [], []
    for (i, j), p in pairs.items():
        row = np.zeros(n_cameras)
        row[j], row[i] = 1.0, -1.0
        rows.append(row[1:])
        values.append(p.offset)
        weights.append(1.0 / p.sigma)
    A = np.array(rows) * np.array(weights)[:, None]
    b = np.array(values) * np.array(weights)
    solution, *_ = np.linalg.lstsq(A, b, rcond=None)
    covariance = np.linalg.pinv(A.T @ A)
    offsets = np.concatenate([[0.0], solution])
    sigma = np.concatenate([[0.0], np.sqrt(np.maximum(np.diag(covariance), 0.0))])
    residuals = {(i, j): float(offsets[j] - offsets[i] - p.offset) for (i, j), p in pairs.items()}
    return offsets, sigma, residuals


def _connected(pairs, n_cameras: int) -> set[int]:
    """The cameras linked to camera 0 through the used pairs."""
    reached, changed = {0}, True
    while changed:
        changed = False
        for i, j in pairs:
            if (i in reached) != (j in reached):
                reached |= {i, j}
                changed = True
    return reached


def _refusal(names, unreached: list[int], tried: dict[tuple[int, int], _Pair]) -> SyncError:
    """One line: which cameras could not be synchronised, and why."""
    reasons = []
    for c in unreached:
        mine = [p for (i, j), p in tried.items() if c in (i, j)]
        shared = max(p.shared for p in mine)
        if shared < MIN_SHARED:
            reasons.append(f"camera {names[c]!r}: too few valid keypoints shared with another "
                           f"camera ({shared} joint detections at best, need {MIN_SHARED})")
        elif max(p.contrast for p in mine) < MIN_CONTRAST:
            reasons.append(f"camera {names[c]!r}: too little motion (the epipolar cost changes "
                           f"by at most {max(p.contrast for p in mine):.3f} a frame away, need "
                           f"{MIN_CONTRAST})")
        else:
            reasons.append(f"camera {names[c]!r}: too little motion to tell the offset (+- "
                           f"{min(p.sigma for p in mine):.2f} frames at best, need "
                           f"{MAX_PAIR_SIGMA})")
    return SyncError("cannot synchronise: " + "; ".join(reasons))


def estimate_offsets(keypoints: Keypoints2D, cameras: list[Camera], max_offset: int,
                     rng: np.random.Generator) -> SyncResult:
    """Every camera's time offset from the person's keypoints (see the module docstring).

    Parameters
    ----------
    keypoints : Keypoints2D
        Of the cameras, in each camera's own frames (the same frame count T), pixels of
        ``cameras``.
    cameras : list of Camera
        The calibration; the first is the reference.
    max_offset : int
        The largest whole offset searched between two cameras, frames (below T).
    rng : numpy.random.Generator
        For the bootstrap.

    Returns
    -------
    SyncResult

    Raises
    ------
    SyncError
        Naming the cameras that share too few keypoints with the others or see too little
        motion.
    """
    names = [c.name for c in cameras]
    if len(cameras) < 2:
        raise SyncError(f"cannot synchronise one camera ({names})")
    if not 0 <= max_offset < keypoints.n_frames - 1:
        raise SyncError(f"the largest offset searched ({max_offset} frames) must be below the "
                        f"{keypoints.n_frames} frames of the keypoints less one")
    x = _normalised(keypoints, cameras)
    tried = {}
    for i, j in combinations(range(len(cameras)), 2):
        focal = 0.5 * (cameras[i].focal_px + cameras[j].focal_px)
        tried[i, j] = _pair(x[:, i], x[:, j], _essential(cameras[i], cameras[j]), focal,
                            max_offset, rng)
    used = {k: p for k, p in tried.items()
            if p.shared >= MIN_SHARED and p.contrast >= MIN_CONTRAST and p.sigma <= MAX_PAIR_SIGMA}
    reached = _connected(used, len(cameras))
    if len(reached) < len(cameras):
        raise _refusal(names, sorted(set(range(len(cameras))) - reached), tried)
    offsets, sigma, residuals = _combine(used, len(cameras))
    pairs = {f"{names[i]}-{names[j]}": {
        "offset": round(p.offset, 4), "uncertainty": round(p.sigma, 4),
        "shared_detections": p.shared, "residual": round(residuals[i, j], 4)}
        for (i, j), p in used.items()}
    return SyncResult(tuple(names), offsets, sigma, pairs)
