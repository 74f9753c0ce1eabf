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
the offset found and the cost rises by at least :data:`MIN_CONTRAST` a frame away (there is
motion to see). The pairs give first offsets: the weighted least-squares solution of
``o_j - o_i = d_ij`` over the used pairs with ``o_ref = 0`` (weights one over the bootstrap
uncertainty).

4. refinement against the other views: a detector's keypoints lie off the joints differently in
   every view (BlazePose's by a few centimetres, depending on the view and the pose), and along
   the direction of motion such an offset looks like a time shift to a pair's epipolar cost.
   With at least :data:`REFINE_CAMERAS` cameras and :data:`REFINE_FRAMES` frames that all of
   them see, around the first offsets (rounded to whole frames, within :data:`REFINE_SPAN`) each
   camera's offset is measured against the other cameras alone: their joints, at their current
   offsets and with left/right labels made consistent once
   (:func:`~eetrack.observation.keypoints.triangulation.triangulate_joints` at the first
   offsets), are triangulated (linear,
   :func:`~eetrack.observation.keypoints.triangulation.weighted_dlt`) and camera c's
   interpolated joints are compared with their projections: per joint the median residual
   over the frames (the view's constant bias) is taken off and the rest scored with
   the Cauchy loss. Every camera is moved to the minimum of its cost (grid of
   :data:`REFINE_STEP`, parabola) in :data:`REFINE_SWEEPS` sweeps, the offsets then referred to
   the first camera again. Each camera's uncertainty is the bootstrap (as in step 3) of its last
   minimum, combined with the first camera's.

A camera whose pairs share too few detections or see no motion, or whose final uncertainty
exceeds :data:`MAX_SIGMA`, is refused.

Unlike a cross-correlation of the keypoints' vertical speed (which needs no calibration and
gives whole frames), the epipolar cost uses the calibration and every direction of motion, and
resolves fractions of a frame.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from eetrack.geometry.body import J
from eetrack.geometry.cameras import Camera
from eetrack.io.frame_sources import own_frames
from eetrack.io.keypoints import Keypoints2D, to_joints15
from eetrack.observation.keypoints.triangulation import (
    MIN_CONFIDENCE,
    SWAPS,
    triangulate_joints,
    weighted_dlt,
)

__all__ = ["SyncError", "SyncResult", "consistent_labels", "estimate_offsets", "pair_cost",
           "shared_frames", "subject_joints", "warn_if_short"]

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
#: the largest uncertainty of a camera's offset that is accepted, frames
MAX_SIGMA = 1.0
#: the refinement (step 4): half width of its search around the first offsets, its grid step
#: and its sweeps over the cameras, frames
REFINE_SPAN, REFINE_STEP, REFINE_SWEEPS = 2.0, 0.05, 3
#: fewest residuals of a camera against the others' triangulation at a candidate offset
MIN_REFINE = 50
#: the refinement needs this many cameras (each measured against at least three others) and
#: reference frames that every camera sees at every candidate offset: with fewer, the constant
#: bias it takes off would also take most of the motion's information
REFINE_CAMERAS, REFINE_FRAMES = 4, 60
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


def shared_frames(keypoints: Keypoints2D) -> int:
    """The frames in which two cameras or more see the most confident person (any joint)."""
    xy, _ = subject_joints(keypoints)  # (T, C, 15, 2)
    seen = np.isfinite(xy).all(axis=-1).any(axis=-1)  # (T, C)
    return int((seen.sum(axis=1) >= 2).sum())


def warn_if_short(keypoints: Keypoints2D, fps: float, minimum_s: float, measured: str,
                  advice: str) -> None:
    """Warn when two cameras or more see the person for under ``minimum_s`` seconds.

    Parameters
    ----------
    keypoints : Keypoints2D
    fps : float
    minimum_s : float
    measured : str
        What shorter recordings gave (with where it was measured).
    advice : str
        What to record instead.
    """
    shared_s = shared_frames(keypoints) / fps
    if shared_s < minimum_s:
        warnings.warn(f"the person is seen by two cameras or more for {shared_s:.1f} s only; "
                      f"{measured}: {advice}", stacklevel=3)


def _normalised(xy: np.ndarray, cameras: list[Camera]) -> np.ndarray:
    """Joints in pixels (T, C, 15, 2) as undistorted normalised points, smoothed, NaN kept.

    Returns
    -------
    ndarray of shape (T, C, 15, 2)
    """
    out = np.full(xy.shape, np.nan)
    for c, cam in enumerate(cameras):
        seen = np.isfinite(xy[:, c]).all(axis=-1)
        if seen.any():
            out[:, c][seen] = cam.undistort_pixels(xy[:, c][seen])
    return _smoothed(out)


def _at(track: np.ndarray, offset: float, times: np.ndarray) -> np.ndarray:
    """A camera's track (T, ...) at reference frames ``times``: its own time ``t - offset``.

    Linear interpolation (:func:`eetrack.io.frame_sources.own_frames`), NaN outside its frames.
    """
    lo, hi, w, inside = own_frames(times, offset, track.shape[0])
    w = w.reshape(-1, *([1] * (track.ndim - 1)))
    return np.where(inside.reshape(w.shape), (1 - w) * track[lo] + w * track[hi], np.nan)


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
    moved = _at(xb, offset, np.arange(xa.shape[0]))
    options = []
    for labels in (np.arange(xa.shape[1]), SWAPS["all"]):
        other = moved[:, labels]
        seen = np.isfinite(xa).all(axis=-1) & np.isfinite(other).all(axis=-1)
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
    return _Pair(best, _bootstrap_sigma(grid, sums, counts, rng), int(shared), float(contrast))


def _bootstrap_sigma(grid: np.ndarray, sums: np.ndarray, counts: np.ndarray,
                     rng: np.random.Generator) -> float:
    """The spread of a cost's minimum over frames resampled in blocks (step 3).

    ``sums`` and ``counts`` (G, N) are the summed loss and count per grid offset and frame; each
    of :data:`BOOTSTRAP` draws weighs blocks of :data:`BLOCK_FRAMES` frames by exponential
    weights (a Bayesian bootstrap). Returns their standard deviation, at least
    :data:`MIN_SIGMA`.
    """
    blocks = np.arange(sums.shape[1]) // BLOCK_FRAMES
    draws = []
    for _ in range(BOOTSTRAP):
        weight = rng.exponential(1.0, blocks.max() + 1)[blocks]
        n = counts @ weight
        draws.append(_parabola_min(grid, np.where(n > 0, (sums @ weight) / np.maximum(n, 1e-12),
                                                  np.nan)))
    return max(float(np.std(draws)), MIN_SIGMA)


# ------------------------------------------------------------------------------- refinement
def consistent_labels(xy: np.ndarray, confidence: np.ndarray, cameras: list[Camera],
                      offsets: np.ndarray) -> np.ndarray:
    """The joints (T, C, 15, 2) with left/right labels made consistent across the views.

    ``xy`` (T, C, 15, 2) pixels and ``confidence`` (T, C, 15) as :func:`subject_joints` gives
    them, ``offsets`` (C,) each camera's, frames (zeros for synchronised cameras). Per
    reference frame t the views' joints at ``offsets`` are triangulated
    (:func:`~eetrack.observation.keypoints.triangulation.triangulate_joints`); a view's swap
    is applied to its own frame nearest ``t - o_c``, and its outlying joints there are removed.
    """
    T, C = xy.shape[:2]
    times = np.arange(T)
    at_ref = np.stack([_at(xy[:, c], offsets[c], times) for c in range(C)], axis=1)
    conf = np.nan_to_num(np.stack([_at(confidence[:, c], offsets[c], times)
                                   for c in range(C)], axis=1))
    out = xy.copy()
    for t in range(T):
        tri = triangulate_joints(at_ref[t], conf[t], cameras)
        own = np.round(t - offsets).astype(np.int64)
        for c, kind in tri.swapped:
            if 0 <= own[c] < T:
                out[own[c], c] = xy[own[c], c, SWAPS[kind]]
        outlier = ~tri.used & (tri.n_views > 0)[None, :]
        for c in np.flatnonzero(outlier.any(axis=1)):
            if 0 <= own[c] < T:
                out[own[c], c, outlier[c]] = np.nan
    return out


def _others_points(x: np.ndarray, cameras: list[Camera], offsets: np.ndarray,
                   times: np.ndarray, c: int) -> np.ndarray:
    """The joints (N, 15, 3) at reference frames ``times`` triangulated without camera c.

    ``x`` (T, C, 15, 2) are normalised points; a joint fewer than two other views see is NaN.
    """
    others = [k for k in range(len(cameras)) if k != c]
    obs = np.stack([_at(x[:, k], offsets[k], times) for k in others])  # (C - 1, N, 15, 2)
    seen = np.isfinite(obs).all(axis=-1)
    enough = seen.sum(axis=0) >= 2
    proj = np.stack([np.hstack([cameras[k].R, cameras[k].t[:, None]]) for k in others])
    points = weighted_dlt(np.where(seen[..., None], obs, 0.0).reshape(len(others), -1, 2),
                          (seen & enough).reshape(len(others), -1).astype(np.float64), proj)
    return np.where(enough.reshape(-1, 1), points, np.nan).reshape(*enough.shape, 3)


def _camera_loss(track: np.ndarray, camera: Camera, offset: float, times: np.ndarray,
                 points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame of ``times`` the loss and count of one camera's joints against ``points``.

    ``track`` (T, 15, 2) is the camera's normalised joints, taken at its own ``t - offset``;
    the pixel residuals to the projections of ``points`` (N, 15, 3) less their median per
    joint (the view's constant bias) are scored with the Cauchy loss (step 4).
    """
    local = points @ camera.R.T + camera.t
    error = (_at(track, offset, times) - local[..., :2] / local[..., 2:3]) * camera.focal_px
    seen = np.isfinite(error).all(axis=-1)
    some = seen.any(axis=0)
    bias = np.zeros((error.shape[1], 2))
    bias[some] = np.nanmedian(error[:, some], axis=0)
    distance = np.linalg.norm(error - bias, axis=-1)
    return (np.where(seen, np.log1p((distance / LOSS_SCALE_PX) ** 2), 0.0).sum(axis=1),
            seen.sum(axis=1).astype(np.float64))


def _refined(x: np.ndarray, cameras: list[Camera], first: np.ndarray,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
    """Step 4: the offsets (C,) and uncertainties (C,); None for too few cameras or frames.

    ``x`` (T, C, 15, 2) are the labelled normalised joints, ``first`` the pairs' offsets.
    """
    T, C = x.shape[:2]
    centre = np.round(first)
    grid = np.arange(-REFINE_SPAN, REFINE_SPAN + REFINE_STEP / 2, REFINE_STEP)
    lo = int(np.ceil(max(0.0, centre.max() + REFINE_SPAN))) + 1
    hi = T - 2 - int(np.ceil(max(0.0, REFINE_SPAN - centre.min())))
    times = np.arange(lo, hi)
    if C < REFINE_CAMERAS or len(times) < REFINE_FRAMES:
        return None
    offsets, sigma = centre.copy(), np.full(C, np.inf)
    for _ in range(REFINE_SWEEPS):
        moved = offsets.copy()
        for c in range(C):
            points = _others_points(x, cameras, offsets, times, c)
            sums, counts = (np.array(v) for v in zip(*(
                _camera_loss(x[:, c], cameras[c], centre[c] + g, times, points) for g in grid),
                strict=True))  # (G, N) each
            n = counts.sum(axis=1)
            cost = np.where(n >= MIN_REFINE, sums.sum(axis=1) / np.maximum(n, 1), np.nan)
            if np.isfinite(cost).any():
                moved[c] = _parabola_min(centre[c] + grid, cost)
                sigma[c] = _bootstrap_sigma(centre[c] + grid, sums, counts, rng)
        offsets = moved - moved[0]
    relative = np.concatenate([[0.0], np.hypot(sigma[1:], sigma[0])])
    return offsets, relative


# ------------------------------------------------------------------------------------ combine
def _combine(pairs: dict[tuple[int, int], _Pair], n_cameras: int
             ) -> tuple[np.ndarray, np.ndarray]:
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
    return offsets, sigma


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
    """One line: which cameras no informative pair links to the others, and why."""
    reasons = []
    for c in unreached:
        mine = [p for (i, j), p in tried.items() if c in (i, j)]
        shared = max(p.shared for p in mine)
        if shared < MIN_SHARED:
            reasons.append(f"camera {names[c]!r}: too few valid keypoints shared with another "
                           f"camera ({shared} joint detections at best, need {MIN_SHARED})")
        else:
            reasons.append(f"camera {names[c]!r}: too little motion (the epipolar cost changes "
                           f"by at most {max(p.contrast for p in mine):.3f} a frame away, need "
                           f"{MIN_CONTRAST})")
    return SyncError("cannot synchronise: " + "; ".join(reasons))


def _uncertain(names, sigma: np.ndarray) -> SyncError | None:
    """One line naming the cameras whose offsets are too uncertain, or None."""
    reasons = [f"camera {names[c]!r}: too little motion to tell the offset (+- {sigma[c]:.2f} "
               f"frames, need {MAX_SIGMA})" for c in np.flatnonzero(sigma > MAX_SIGMA)]
    return SyncError("cannot synchronise: " + "; ".join(reasons)) if reasons else None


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
        Naming the cameras that share too few keypoints with the others, see too little
        motion or whose offset stays uncertain.
    """
    names = [c.name for c in cameras]
    if len(cameras) < 2:
        raise SyncError(f"cannot synchronise one camera ({names})")
    if not 0 <= max_offset < keypoints.n_frames - 1:
        raise SyncError(f"the largest offset searched ({max_offset} frames) must be below the "
                        f"{keypoints.n_frames} frames of the keypoints less one")
    xy, confidence = subject_joints(keypoints)
    x = _normalised(xy, cameras)
    tried = {}
    for i, j in combinations(range(len(cameras)), 2):
        focal = 0.5 * (cameras[i].focal_px + cameras[j].focal_px)
        tried[i, j] = _pair(x[:, i], x[:, j], _essential(cameras[i], cameras[j]), focal,
                            max_offset, rng)
    used = {k: p for k, p in tried.items() if p.shared >= MIN_SHARED
            and p.contrast >= MIN_CONTRAST and np.isfinite(p.sigma)}
    reached = _connected(used, len(cameras))
    if len(reached) < len(cameras):
        raise _refusal(names, sorted(set(range(len(cameras))) - reached), tried)
    offsets, sigma = _combine(used, len(cameras))
    refined = _refined(_normalised(consistent_labels(xy, confidence, cameras, offsets), cameras),
                       cameras, offsets, rng)
    if refined is not None:
        offsets, sigma = refined
    if (refusal := _uncertain(names, sigma)) is not None:
        raise refusal
    residuals = {(i, j): float(offsets[j] - offsets[i] - p.offset) for (i, j), p in used.items()}
    pairs = {f"{names[i]}-{names[j]}": {
        "offset": round(p.offset, 4), "uncertainty": round(p.sigma, 4),
        "shared_detections": p.shared, "residual": round(residuals[i, j], 4)}
        for (i, j), p in used.items()}
    return SyncResult(tuple(names), offsets, sigma, pairs)
