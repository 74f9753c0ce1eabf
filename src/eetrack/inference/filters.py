r"""Particle-filter core: log weights, resampling schemes, SIR and the annealed particle filter.

The model
---------
Both trackers of eetrack (the pose tracker and the four end-effector trackers) estimate a state
:math:`x_t` (a vector of length D) from the observations :math:`y_{1:t}` by the Bayesian filtering
recursion of the paper, eqs. (1)-(2):

.. math::

    p(x_t \mid y_{1:t}) = k_t \, p(y_t \mid x_t)
        \int p(x_t \mid x_{t-1}) \, p(x_{t-1} \mid y_{1:t-1}) \, dx_{t-1},

where :math:`p(y_t \mid x_t)` is the likelihood (for the pose, :math:`P(g_t \mid x_t)
P(z_t \mid x_t)`, eqs. 3-5), :math:`p(x_t \mid x_{t-1})` the motion model (eq. 8) and
:math:`k_t` a normalising constant. The posterior is approximated by P weighted particles
:math:`\{x^{(i)}, w^{(i)}\}_{i=1}^P`, stored as ``particles : ndarray of shape (P, D)`` (particles
on the first axis) and ``logw : ndarray of shape (P,)``. Weights always live in log space:
``logw[i] = log w[i]``, with ``-inf`` for a particle of zero weight (an impossible pose). They are
*normalised* when :math:`\sum_i \exp(\text{logw}_i) = 1` (:func:`normalise_log_weights`). The
effective sample size :math:`\text{ESS} = 1 / \sum_i w_i^2` (:func:`effective_sample_size`) is P
for uniform weights and 1 when one particle carries all the weight; the estimate of the state is the
posterior mean :math:`\hat x = \sum_i w_i x^{(i)}` (:func:`weighted_mean`).

Resampling draws P ancestor indices :math:`a_1, \dots, a_P` such that index i is drawn
:math:`P w_i` times on average. The schemes are pure functions ``(logw, rng) -> indices``
(:data:`RESAMPLERS`): multinomial (P independent uniforms), stratified (one uniform in each of the P
strata :math:`[k/P, (k + 1)/P)`) and systematic (one uniform offset shared by all strata; the count
of index i is :math:`\lfloor P w_i \rfloor` or :math:`\lceil P w_i \rceil`, the lowest variance,
and the default).

The two callables that a tracker provides:

* ``propagate(particles, scale, rng) -> ndarray of shape (P, D)`` samples the motion model
  :math:`p(x_t \mid x_{t-1})` with its noise standard deviations multiplied by ``scale`` (and
  enforces the joint limits). The annealed filter also uses it, with ``scale < 1``, to diffuse the
  particles between layers, so it must perturb its input with zero-mean noise (the random walk of
  eq. 8); a model with a deterministic drift would apply the drift again at every layer.
* ``log_likelihood(particles) -> ndarray of shape (P,)`` returns :math:`\log p(y_t \mid x^{(i)})`
  up to a constant, ``-inf`` for impossible particles.

Sequential importance resampling (:func:`sir_step`)
---------------------------------------------------
The "traditional particle filter" baseline (Isard and Blake's Condensation): resample the previous
set by its weights, propagate every particle through the motion model, weight by the likelihood:

.. math::

    x_t^{(i)} \sim p(x_t \mid x_{t-1}^{(a_i)}), \qquad
    w_t^{(i)} \propto p(y_t \mid x_t^{(i)}).

It evaluates the likelihood once per particle: ``n_evaluations = P``.

Annealed particle filter (:func:`annealed_step`)
------------------------------------------------
Deutscher, Blake and Reid (CVPR 2000). In high dimension the likelihood is so peaked that SIR puts
all the weight on one or two particles. The annealed filter instead runs L layers on the same
frame, weighting layer m by a flattened likelihood :math:`p(y_t \mid x)^{\beta_m}`:

1. resample the previous set and propagate it with the full motion model (``scale = 1``);
2. for m = 1, ..., L: evaluate :math:`\ell_i = \log p(y_t \mid x^{(i)})`; choose :math:`\beta_m`
   so that the survival rate :math:`\alpha(\beta) = \text{ESS}(\beta \ell) / P` equals the target
   ``survival`` (:func:`annealing_exponent`), and at least :math:`\beta_{m-1}`; set
   :math:`\log w_i = \beta_m \ell_i`; except after the last layer, resample and diffuse with
   ``propagate(particles, s_m, rng)``.

Deutscher multiplies the diffusion covariance by the survival rate at every layer, so the standard
deviation scale after layer m is :math:`s_m = d^m` with the per-layer decay
:math:`d = \sqrt{\alpha}` by default (:math:`\approx 0.71` for :math:`\alpha = 0.5`: the spread
halves every two layers); ``diffusion_decay`` sets d explicitly. The estimate is the weighted mean
of the last layer. The final weights come from the tempered likelihood
:math:`p(y_t \mid x)^{\beta_L}`, so the annealed filter is a search for the posterior mode rather
than an exact Bayesian filter. It evaluates the likelihood once per particle and layer:
``n_evaluations = P * L``; compare SIR and annealing at an equal number of evaluations.

References
----------
M. Isard and A. Blake, "CONDENSATION - conditional density propagation for visual tracking",
IJCV 29(1), 1998. J. Deutscher, A. Blake and I. Reid, "Articulated body motion capture by annealed
particle filtering", CVPR 2000. N. Chopin and O. Papaspiliopoulos, "An Introduction to Sequential
Monte Carlo", Springer 2020 (chapter 9, resampling).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from eetrack.fixed_order import exp, logsumexp, pairwise_sum

__all__ = [
    "RESAMPLERS",
    "StepResult",
    "annealed_step",
    "annealing_exponent",
    "effective_sample_size",
    "multinomial_resample",
    "normalise_log_weights",
    "sir_step",
    "stratified_resample",
    "systematic_resample",
    "weighted_mean",
]

Propagate = Callable[[NDArray[np.float64], float, np.random.Generator], NDArray[np.float64]]
LogLikelihood = Callable[[NDArray[np.float64]], NDArray[np.float64]]

_BETA_MAX = 1e6  # exponent returned when no finite exponent brings the survival rate down
_MAX_BISECTIONS = 200


def _check_log_values(values: NDArray, name: str, size: int | None = None) -> NDArray[np.float64]:
    """Return ``values`` as a float vector; reject wrong shapes, NaN and +inf."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.shape[0] == 0:
        raise ValueError(f"{name} must be a non-empty 1D array, got shape {values.shape}")
    if size is not None and values.shape[0] != size:
        raise ValueError(f"{name} must have shape ({size},) (one per particle), got {values.shape}")
    for bad, label in ((np.isnan(values), "NaN"), (np.isposinf(values), "+inf")):
        if bad.any():
            raise ValueError(f"{name} contains {label} (first at index {int(np.argmax(bad))})")
    return values


def _check_particles(particles: NDArray, logw: NDArray) -> tuple[NDArray, NDArray]:
    """Validate a weighted particle set: ``particles`` (P, D) and ``logw`` (P,)."""
    particles = np.asarray(particles, dtype=float)
    if particles.ndim != 2:
        raise ValueError(f"particles must have shape (P, D), got {particles.shape}")
    return particles, _check_log_values(logw, "logw", particles.shape[0])


def normalise_log_weights(logw: NDArray) -> NDArray[np.float64]:
    """Normalise log weights so that the weights sum to one.

    Parameters
    ----------
    logw : ndarray of shape (P,)
        Unnormalised log weights; ``-inf`` marks a particle of zero weight.

    Returns
    -------
    ndarray of shape (P,)
        ``logw - logsumexp(logw)``. If every weight is zero (all ``-inf``) the weights are reset to
        uniform, ``-log(P)`` each.

    Raises
    ------
    ValueError
        If ``logw`` is not a non-empty vector or contains NaN or +inf.
    """
    logw = _check_log_values(logw, "logw")
    if np.isneginf(logw).all():
        return np.full(logw.shape, -np.log(logw.shape[0]))
    return logw - logsumexp(logw)


def effective_sample_size(logw: NDArray) -> float:
    """Effective sample size ``1 / sum(w**2)`` of the normalised weights.

    Parameters
    ----------
    logw : ndarray of shape (P,)
        Log weights, normalised or not.

    Returns
    -------
    float
        Between 1 (one particle carries all the weight) and P (uniform weights).
    """
    return math.exp(-logsumexp(2.0 * normalise_log_weights(logw)))


def _indices_from_uniforms(logw: NDArray, uniforms: NDArray[np.float64]) -> NDArray[np.intp]:
    """Inverse-CDF lookup: the index i with ``cdf[i - 1] <= u < cdf[i]`` for each uniform u."""
    cdf = np.cumsum(exp(normalise_log_weights(logw)))
    cdf /= cdf[-1]  # zero-weight particles keep a flat CDF and are never drawn
    return np.searchsorted(cdf, uniforms, side="right")


def multinomial_resample(logw: NDArray, rng: np.random.Generator) -> NDArray[np.intp]:
    """Multinomial resampling: P independent draws from the weights.

    Parameters
    ----------
    logw : ndarray of shape (P,)
        Log weights, normalised or not.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    ndarray of shape (P,) of int
        Ancestor indices; index i is drawn ``P * w[i]`` times on average.
    """
    return _indices_from_uniforms(logw, rng.random(np.shape(logw)[0]))


def stratified_resample(logw: NDArray, rng: np.random.Generator) -> NDArray[np.intp]:
    """Stratified resampling: one uniform draw in each stratum ``[k/P, (k + 1)/P)``.

    Parameters
    ----------
    logw : ndarray of shape (P,)
        Log weights, normalised or not.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    ndarray of shape (P,) of int
        Ancestor indices in increasing order; index i is drawn ``P * w[i]`` times on average.
    """
    n = np.shape(logw)[0]
    return _indices_from_uniforms(logw, (np.arange(n) + rng.random(n)) / n)


def systematic_resample(logw: NDArray, rng: np.random.Generator) -> NDArray[np.intp]:
    """Systematic resampling: the P strata share one uniform offset.

    Parameters
    ----------
    logw : ndarray of shape (P,)
        Log weights, normalised or not.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    ndarray of shape (P,) of int
        Ancestor indices in increasing order; index i is drawn ``floor(P * w[i])`` or
        ``ceil(P * w[i])`` times, ``P * w[i]`` on average.
    """
    n = np.shape(logw)[0]
    return _indices_from_uniforms(logw, (np.arange(n) + rng.random()) / n)


RESAMPLERS: dict[str, Callable[[NDArray, np.random.Generator], NDArray[np.intp]]] = {
    "systematic": systematic_resample,
    "stratified": stratified_resample,
    "multinomial": multinomial_resample,
}


def _resampler(name: str) -> Callable[[NDArray, np.random.Generator], NDArray[np.intp]]:
    try:
        return RESAMPLERS[name]
    except KeyError:
        raise ValueError(
            f"unknown resampling scheme {name!r}; choose one of {sorted(RESAMPLERS)}"
        ) from None


def weighted_mean(particles: NDArray, logw: NDArray) -> NDArray[np.float64]:
    """Weighted mean of the particles, the filter's state estimate.

    Parameters
    ----------
    particles : ndarray of shape (P, D)
        Particle states.
    logw : ndarray of shape (P,)
        Log weights, normalised or not.

    Returns
    -------
    ndarray of shape (D,)
        ``sum_i w[i] * particles[i]`` with the normalised weights, summed over i in order (not
        by BLAS, whose order depends on the CPU: issue #15).
    """
    particles, logw = _check_particles(particles, logw)
    return np.sum(exp(normalise_log_weights(logw))[:, None] * particles, axis=0)


@njit(cache=True, nogil=True)
def _survival_rate(shifted, n, beta, w, ww):
    """``ESS(beta * loglik) / P`` for ``beta > 0``.

    ``shifted`` holds the finite log-likelihoods minus their maximum (the others have zero
    weight), ``n`` the number of particles; ``ESS = (sum w)^2 / sum w^2``. ``w`` and ``ww`` are
    scratch vectors of ``shifted``'s size. Compiled with the C library's exp and NumPy's
    summation order (:func:`eetrack.fixed_order.pairwise_sum`): the bits of the NumPy
    expression ``w.sum() ** 2 / np.sum(w * w) / n``, which no BLAS touches (issue #15).
    """
    m = shifted.shape[0]
    for i in range(m):
        w[i] = math.exp(beta * shifted[i])
        ww[i] = w[i] * w[i]
    total = 0.0 + pairwise_sum(w, 0, m)
    return math.pow(total, 2.0) / (0.0 + pairwise_sum(ww, 0, m)) / n


@njit(cache=True, nogil=True)
def _bisect_exponent(shifted, n, survival, tol, spread):
    """The search of :func:`annealing_exponent` once its edge cases are handled."""
    w, ww = np.empty(shifted.shape[0]), np.empty(shifted.shape[0])
    lo, hi = 0.0, 1.0 / spread
    while _survival_rate(shifted, n, hi, w, ww) >= survival:
        lo, hi = hi, 2.0 * hi
        if hi >= _BETA_MAX:
            return _BETA_MAX
    for _ in range(_MAX_BISECTIONS):
        beta = 0.5 * (lo + hi)
        alpha = _survival_rate(shifted, n, beta, w, ww)
        if abs(alpha - survival) <= tol:
            return beta
        if alpha > survival:
            lo = beta
        else:
            hi = beta
    return 0.5 * (lo + hi)


def annealing_exponent(loglik: NDArray, survival: float = 0.5, tol: float = 1e-6) -> float:
    """Exponent beta of an annealing layer whose survival rate equals ``survival``.

    The survival rate of the tempered weights ``w_i ∝ exp(beta * loglik_i)`` is
    ``alpha(beta) = ESS / P``. It decreases monotonically from the fraction of possible particles
    (finite ``loglik``) as beta -> 0+ to the fraction of particles at the maximum as beta -> inf.
    beta is found by bisection: an upper bound starting at ``1 / spread`` (``spread`` is the range
    of the finite log-likelihoods) is doubled until ``alpha < survival``, then the bracket is halved
    until ``|alpha(beta) - survival| <= tol``.

    Parameters
    ----------
    loglik : ndarray of shape (P,)
        Log-likelihoods; ``-inf`` for impossible particles, which get zero weight for every beta.
    survival : float, default 0.5
        Target survival rate, in (0, 1].
    tol : float, default 1e-6
        Tolerance on the survival rate.

    Returns
    -------
    float
        beta > 0. Two edge cases have no root. If even beta -> 0+ leaves a survival rate of at most
        ``survival`` (too many impossible particles), the small exponent
        ``tol / max(spread, 1)`` is returned, which changes the weights of the possible particles by
        a factor of at most ``exp(tol)``. If the survival rate stays above ``survival`` for every
        beta (all finite log-likelihoods equal, or too many ties at the maximum), the cap ``1e6``
        is returned. When every particle is impossible the weights are uniform
        (:func:`normalise_log_weights`) and the cap is returned too.
    """
    loglik = _check_log_values(loglik, "loglik")
    if not 0.0 < survival <= 1.0:
        raise ValueError(f"survival must be in (0, 1], got {survival}")
    if tol <= 0.0:
        raise ValueError(f"tol must be positive, got {tol}")
    n = loglik.shape[0]
    finite = loglik[np.isfinite(loglik)]
    if finite.size == 0:
        return _BETA_MAX
    spread = float(finite.max() - finite.min())
    if finite.size / n <= survival:
        return tol / max(spread, 1.0)
    if np.count_nonzero(finite == finite.max()) / n >= survival:
        return _BETA_MAX
    shifted = finite - finite.max()
    return float(_bisect_exponent(shifted, n, float(survival), float(tol), spread))


@dataclass(frozen=True, eq=False)
class StepResult:
    """The weighted particle set after one filter step.

    Attributes
    ----------
    particles : ndarray of shape (P, D)
        Particles of the final weighting.
    logw : ndarray of shape (P,)
        Their normalised log weights (before any resampling of the next step).
    estimate : ndarray of shape (D,)
        Weighted mean of ``particles``.
    n_evaluations : int
        Number of particle likelihood evaluations: P for SIR, P * L for L annealing layers.
    ess : float
        Effective sample size of ``logw``.
    betas : tuple of float
        Likelihood exponents used, one per layer; ``(1.0,)`` for SIR.
    """

    particles: NDArray[np.float64]
    logw: NDArray[np.float64]
    estimate: NDArray[np.float64]
    n_evaluations: int
    ess: float
    betas: tuple[float, ...]


def _propagate(propagate: Propagate, particles: NDArray, scale: float, rng: np.random.Generator):
    moved = np.asarray(propagate(particles, scale, rng), dtype=float)
    if moved.shape != particles.shape:
        raise ValueError(
            f"propagate returned shape {moved.shape}, expected the input shape {particles.shape}"
        )
    return moved


def _evaluate(log_likelihood: LogLikelihood, particles: NDArray) -> NDArray[np.float64]:
    return _check_log_values(
        log_likelihood(particles), "log_likelihood(particles)", particles.shape[0]
    )


def sir_step(
    particles: NDArray,
    logw: NDArray,
    propagate: Propagate,
    log_likelihood: LogLikelihood,
    rng: np.random.Generator,
    resample: str = "systematic",
) -> StepResult:
    """One step of sequential importance resampling (Condensation).

    Parameters
    ----------
    particles : ndarray of shape (P, D)
        Particles of the previous frame.
    logw : ndarray of shape (P,)
        Their log weights.
    propagate : callable
        ``propagate(particles, scale, rng) -> ndarray of shape (P, D)``, the motion model; called
        once with ``scale = 1``.
    log_likelihood : callable
        ``log_likelihood(particles) -> ndarray of shape (P,)``; called once.
    rng : numpy.random.Generator
        Source of randomness.
    resample : {"systematic", "stratified", "multinomial"}, default "systematic"
        Resampling scheme (:data:`RESAMPLERS`).

    Returns
    -------
    StepResult
        Weighted by the likelihood, ``n_evaluations = P``, ``betas = (1.0,)``.
    """
    particles, logw = _check_particles(particles, logw)
    ancestors = _resampler(resample)(logw, rng)
    moved = _propagate(propagate, particles[ancestors], 1.0, rng)
    new_logw = normalise_log_weights(_evaluate(log_likelihood, moved))
    return StepResult(
        particles=moved,
        logw=new_logw,
        estimate=weighted_mean(moved, new_logw),
        n_evaluations=moved.shape[0],
        ess=effective_sample_size(new_logw),
        betas=(1.0,),
    )


def annealed_step(
    particles: NDArray,
    logw: NDArray,
    propagate: Propagate,
    log_likelihood: LogLikelihood,
    rng: np.random.Generator,
    layers: int = 5,
    survival: float = 0.5,
    diffusion_decay: float | None = None,
    resample: str = "systematic",
    coarse: LogLikelihood | None = None,
    coarse_layers: int = 0,
) -> StepResult:
    """One frame of the annealed particle filter (Deutscher, Blake and Reid, 2000).

    Parameters
    ----------
    particles : ndarray of shape (P, D)
        Particles of the previous frame.
    logw : ndarray of shape (P,)
        Their log weights.
    propagate : callable
        ``propagate(particles, scale, rng) -> ndarray of shape (P, D)``: called with ``scale = 1``
        (the motion model), then after layer m = 1, ..., L - 1 with ``scale = diffusion_decay**m``
        to diffuse the resampled particles.
    log_likelihood : callable
        ``log_likelihood(particles) -> ndarray of shape (P,)``; called once per layer.
    rng : numpy.random.Generator
        Source of randomness.
    layers : int, default 5
        Number of annealing layers L (L = 1 is SIR with a tempered likelihood).
    survival : float, default 0.5
        Target survival rate ``ESS / P`` of every layer (:func:`annealing_exponent`).
    diffusion_decay : float, optional
        Factor applied to the diffusion standard deviation at every layer, in (0, 1]. Default
        ``sqrt(survival)``: Deutscher's rule, the covariance multiplied by the survival rate.
    resample : {"systematic", "stratified", "multinomial"}, default "systematic"
        Resampling scheme (:data:`RESAMPLERS`).
    coarse : callable, optional
        A cheaper approximation of ``log_likelihood`` (the same signature), used instead of it
        in the first ``coarse_layers`` layers: a coarse-to-fine search, where the early
        layers, whose diffusion is wide, only need to find the region of the mode.
    coarse_layers : int, default 0
        Layers weighted by ``coarse``; the last ``layers - coarse_layers`` use
        ``log_likelihood``, so the returned weights are always the full likelihood's.

    Returns
    -------
    StepResult
        Particles and weights of the last layer, ``n_evaluations = P * layers``, the exponents of
        the layers in ``betas`` (non-decreasing).
    """
    particles, logw = _check_particles(particles, logw)
    if layers < 1:
        raise ValueError(f"layers must be at least 1, got {layers}")
    if not 0 <= coarse_layers < layers:
        raise ValueError(f"coarse_layers must lie in [0, {layers}), got {coarse_layers}")
    decay = np.sqrt(survival) if diffusion_decay is None else diffusion_decay
    if not 0.0 < decay <= 1.0:
        raise ValueError(f"diffusion_decay must be in (0, 1], got {diffusion_decay}")
    resampler = _resampler(resample)
    x = _propagate(propagate, particles[resampler(logw, rng)], 1.0, rng)
    betas: list[float] = []
    for m in range(1, layers + 1):
        loglik = _evaluate(coarse if coarse is not None and m <= coarse_layers
                           else log_likelihood, x)
        beta = max(annealing_exponent(loglik, survival), betas[-1] if betas else 0.0)
        betas.append(beta)
        layer_logw = normalise_log_weights(beta * loglik)
        if m < layers:
            x = _propagate(propagate, x[resampler(layer_logw, rng)], float(decay**m), rng)
    return StepResult(
        particles=x,
        logw=layer_logw,
        estimate=weighted_mean(x, layer_logw),
        n_evaluations=x.shape[0] * layers,
        ess=effective_sample_size(layer_logw),
        betas=tuple(betas),
    )
