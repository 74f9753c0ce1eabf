"""Tests of the particle-filter core: weights, resampling, annealing exponent, SIR and annealing."""

import math

import numpy as np
import pytest

from eetrack.inference import filters
from eetrack.inference.filters import (
    RESAMPLERS,
    StepResult,
    annealed_step,
    annealing_exponent,
    effective_sample_size,
    normalise_log_weights,
    sir_step,
    systematic_resample,
    weighted_mean,
)

WEIGHTS = np.array([0.3, 0.25, 0.15, 0.1, 0.1, 0.05, 0.05, 0.0])


def random_walk(sigma):
    """A ``propagate`` callable: isotropic Gaussian random walk with standard deviation sigma."""

    def propagate(particles, scale, rng):
        return particles + sigma * scale * rng.standard_normal(particles.shape)

    return propagate


def gaussian_log_likelihood(centre, sigma):
    """A ``log_likelihood`` callable: log N(x; centre, sigma^2 I) up to a constant."""

    def log_likelihood(particles):
        return -0.5 * np.sum((particles - centre) ** 2, axis=1) / sigma**2

    return log_likelihood


# --- weights -------------------------------------------------------------------------------------


def test_normalise_sums_to_one_and_ignores_constants():
    logw = np.random.default_rng(0).normal(size=50) * 10.0
    lw = normalise_log_weights(logw)
    assert np.exp(lw).sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(normalise_log_weights(logw + 1234.5), lw, atol=1e-9)
    np.testing.assert_allclose(normalise_log_weights(logw - 1e4), lw, atol=1e-9)


def test_normalise_handles_minus_infinity():
    lw = normalise_log_weights(np.array([0.0, -np.inf, 0.0, -np.inf]))
    np.testing.assert_allclose(np.exp(lw), [0.5, 0.0, 0.5, 0.0])
    uniform = normalise_log_weights(np.full(4, -np.inf))
    np.testing.assert_allclose(np.exp(uniform), np.full(4, 0.25))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_normalise_rejects_nan_and_plus_infinity(bad):
    with pytest.raises(ValueError, match="index 2"):
        normalise_log_weights(np.array([0.0, 1.0, bad]))


def test_normalise_rejects_bad_shapes():
    with pytest.raises(ValueError, match="1D"):
        normalise_log_weights(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="non-empty"):
        normalise_log_weights(np.zeros(0))


def test_effective_sample_size():
    assert effective_sample_size(np.zeros(40)) == pytest.approx(40.0)
    one_hot = np.full(40, -np.inf)
    one_hot[7] = 3.0
    assert effective_sample_size(one_hot) == pytest.approx(1.0)
    assert effective_sample_size(np.array([0.0, 0.0, -np.inf, -np.inf])) == pytest.approx(2.0)


def test_weighted_mean():
    particles = np.array([[0.0, 1.0], [2.0, 3.0], [100.0, 100.0]])
    logw = np.array([np.log(0.25), np.log(0.75), -np.inf]) + 5.0
    np.testing.assert_allclose(weighted_mean(particles, logw), [1.5, 2.5])
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        weighted_mean(particles, np.zeros(2))


# --- resampling ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_resamplers_are_unbiased(name):
    resample = RESAMPLERS[name]
    rng = np.random.default_rng(1)
    n, draws = WEIGHTS.size, 4000
    with np.errstate(divide="ignore"):
        logw = np.log(WEIGHTS) - 2.0  # log(0) = -inf, a zero weight
    counts = np.array([np.bincount(resample(logw, rng), minlength=n) for _ in range(draws)])
    assert counts.shape == (draws, n)
    assert (counts.sum(axis=1) == n).all()
    assert (counts[:, -1] == 0).all()  # zero weight, never drawn
    # standard error of a mean count is at most sqrt(n / 4 / draws) = 0.022
    np.testing.assert_allclose(counts.mean(axis=0), n * WEIGHTS, atol=0.1)


def test_systematic_counts_are_within_one_of_expectation():
    rng = np.random.default_rng(2)
    for _ in range(500):
        logw = rng.normal(size=30) * 2.0
        w = np.exp(normalise_log_weights(logw))
        counts = np.bincount(systematic_resample(logw, rng), minlength=30)
        assert np.all(np.abs(counts - 30 * w) < 1.0)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_resamplers_are_reproducible(name):
    logw = np.random.default_rng(3).normal(size=100)
    a = RESAMPLERS[name](logw, np.random.default_rng(42))
    b = RESAMPLERS[name](logw, np.random.default_rng(42))
    c = RESAMPLERS[name](logw, np.random.default_rng(43))
    assert a.shape == (100,)
    assert np.issubdtype(a.dtype, np.integer)
    assert a.min() >= 0
    assert a.max() < 100
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


class _ZeroUniform:
    """Stands in for a Generator whose uniform draw is exactly 0, the edge of the first stratum."""

    def random(self, size=None):
        return 0.0 if size is None else np.zeros(size)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_resamplers_never_draw_zero_weights_at_stratum_edges(name):
    logw = np.array([-np.inf, 0.0, -np.inf, 0.0])
    indices = RESAMPLERS[name](logw, _ZeroUniform())
    assert set(indices.tolist()) <= {1, 3}


# --- annealing exponent --------------------------------------------------------------------------


@pytest.mark.parametrize("survival", [0.1, 0.5, 0.8])
def test_annealing_exponent_hits_target_survival(survival):
    rng = np.random.default_rng(4)
    for scale in (0.01, 1.0, 1e3):
        loglik = -scale * rng.chisquare(20, size=300)
        beta = annealing_exponent(loglik, survival)
        assert beta > 0.0
        assert effective_sample_size(beta * loglik) / 300 == pytest.approx(survival, abs=1e-3)


def test_annealing_exponent_constant_loglik_returns_cap():
    loglik = np.full(50, -3.0)
    beta = annealing_exponent(loglik, 0.5)
    assert beta == pytest.approx(1e6)
    assert effective_sample_size(beta * loglik) == pytest.approx(50.0)


def test_annealing_exponent_ties_at_maximum_return_cap():
    loglik = np.concatenate([np.zeros(60), -np.arange(1.0, 41.0)])  # 60 % at the maximum
    assert annealing_exponent(loglik, 0.5) == pytest.approx(1e6)


def test_annealing_exponent_with_an_impossible_particle():
    loglik = -np.random.default_rng(5).chisquare(10, size=100)
    loglik[17] = -np.inf
    beta = annealing_exponent(loglik, 0.5)
    lw = normalise_log_weights(beta * loglik)
    assert np.exp(lw[17]) == 0.0
    assert effective_sample_size(lw) / 100 == pytest.approx(0.5, abs=1e-3)


def test_annealing_exponent_too_many_impossible_particles_gives_small_beta():
    loglik = -np.random.default_rng(6).chisquare(10, size=100)
    loglik[:70] = -np.inf  # even beta -> 0+ leaves a survival rate of 0.3 < 0.5
    beta = annealing_exponent(loglik, 0.5)
    assert 0.0 < beta < 1e-5
    assert effective_sample_size(beta * loglik) / 100 == pytest.approx(0.3, abs=1e-3)
    assert annealing_exponent(np.full(10, -np.inf), 0.5) > 0.0


def test_annealing_exponent_rejects_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        annealing_exponent(np.array([0.0, np.nan, -1.0]))
    with pytest.raises(ValueError, match="survival"):
        annealing_exponent(np.zeros(3), survival=0.0)


# --- SIR -----------------------------------------------------------------------------------------


def kalman_and_sir_rmse(seed, steps=50, dim=2, q=0.2, r=0.5, prior=1.0, n=2000):
    """Simulate a Gaussian random walk observed in Gaussian noise; RMSE of Kalman and of SIR."""
    rng = np.random.default_rng(seed)
    state = prior * rng.standard_normal(dim)
    truth, observations = [], []
    for _ in range(steps):
        state = state + q * rng.standard_normal(dim)
        truth.append(state)
        observations.append(state + r * rng.standard_normal(dim))
    truth = np.array(truth)

    mean, var, kalman = np.zeros(dim), prior**2, []
    for y in observations:
        var = var + q**2
        gain = var / (var + r**2)
        mean = mean + gain * (y - mean)
        var = (1.0 - gain) * var
        kalman.append(mean)

    pf_rng = np.random.default_rng(seed + 1)
    particles, logw, sir = prior * pf_rng.standard_normal((n, dim)), np.zeros(n), []
    for y in observations:
        result = sir_step(particles, logw, random_walk(q), gaussian_log_likelihood(y, r), pf_rng)
        particles, logw = result.particles, result.logw
        sir.append(result.estimate)

    def rmse(estimates):
        return float(np.sqrt(np.mean(np.sum((np.array(estimates) - truth) ** 2, axis=1))))

    return rmse(kalman), rmse(sir), float(np.sqrt(np.mean((np.array(sir) - kalman) ** 2)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sir_matches_kalman_filter(seed):
    kalman_rmse, sir_rmse, gap = kalman_and_sir_rmse(seed)
    # measured (seeds 0-2): SIR RMSE within 1 % of the Kalman RMSE, 0.009-0.013 from its mean
    assert sir_rmse <= 1.1 * kalman_rmse
    assert gap < 0.15 * kalman_rmse


def test_sir_step_result():
    rng = np.random.default_rng(7)
    particles = rng.standard_normal((300, 3))

    def log_likelihood(x):
        return np.where(x[:, 0] > 0.0, -0.5 * np.sum(x**2, axis=1), -np.inf)

    result = sir_step(particles, np.zeros(300), random_walk(0.1), log_likelihood, rng)
    assert isinstance(result, StepResult)
    assert result.particles.shape == (300, 3)
    assert result.estimate.shape == (3,)
    assert result.n_evaluations == 300
    assert result.betas == (1.0,)
    assert np.exp(result.logw).sum() == pytest.approx(1.0)
    assert np.all(np.exp(result.logw[result.particles[:, 0] <= 0.0]) == 0.0)
    assert result.estimate[0] > 0.0
    assert result.ess == pytest.approx(effective_sample_size(result.logw))


def test_steps_reject_bad_input():
    rng = np.random.default_rng(8)
    particles, logw = np.zeros((10, 2)), np.zeros(10)
    loglik = gaussian_log_likelihood(np.zeros(2), 1.0)
    with pytest.raises(ValueError, match="unknown resampling scheme 'residual'"):
        sir_step(particles, logw, random_walk(1.0), loglik, rng, resample="residual")
    with pytest.raises(ValueError, match="propagate returned shape"):
        sir_step(particles, logw, lambda x, s, r: x[:, :1], loglik, rng)
    with pytest.raises(ValueError, match="log_likelihood"):
        annealed_step(particles, logw, random_walk(1.0), lambda x: np.zeros(9), rng)
    with pytest.raises(ValueError, match="layers"):
        annealed_step(particles, logw, random_walk(1.0), loglik, rng, layers=0)


# --- annealed particle filter --------------------------------------------------------------------


def test_annealed_step_layers_scales_and_betas():
    scales = []

    def propagate(particles, scale, rng):
        scales.append(scale)
        return particles + 0.3 * scale * rng.standard_normal(particles.shape)

    rng = np.random.default_rng(9)
    loglik = gaussian_log_likelihood(np.full(4, 0.2), 0.05)
    result = annealed_step(np.zeros((100, 4)), np.zeros(100), propagate, loglik, rng, layers=5)
    np.testing.assert_allclose(scales, np.sqrt(0.5) ** np.arange(5))  # std halves every 2 layers
    assert result.n_evaluations == 500
    assert len(result.betas) == 5
    assert all(b1 >= b0 for b0, b1 in zip(result.betas, result.betas[1:], strict=False))
    assert np.exp(result.logw).sum() == pytest.approx(1.0)
    assert result.ess / 100 == pytest.approx(0.5, abs=1e-3)
    np.testing.assert_allclose(result.estimate, weighted_mean(result.particles, result.logw))

    scales.clear()
    annealed_step(np.zeros((100, 4)), np.zeros(100), propagate, loglik, rng, 3, 0.5, 0.5)
    np.testing.assert_allclose(scales, [1.0, 0.5, 0.25])


def test_annealed_step_keeps_betas_non_decreasing():
    calls = []

    def sharpening_log_likelihood(particles):
        calls.append(None)  # the second layer's log-likelihood is 10x steeper
        return -(10.0 ** (len(calls) - 1)) * np.sum(particles**2, axis=1)

    rng = np.random.default_rng(10)
    result = annealed_step(
        rng.standard_normal((200, 3)),
        np.zeros(200),
        random_walk(1e-3),
        sharpening_log_likelihood,
        rng,
        layers=2,
    )
    assert result.betas[1] == result.betas[0]  # the unconstrained exponent would be ~10x smaller
    assert result.ess / 200 < 0.5


def test_coarse_layers_use_the_coarse_likelihood_first_and_end_on_the_full_one():
    used = []

    def counted(name, loglik):
        def call(particles):
            used.append(name)
            return loglik(particles)
        return call

    full = gaussian_log_likelihood(np.full(4, 0.2), 0.05)
    coarse = gaussian_log_likelihood(np.full(4, 0.25), 0.1)
    start = np.zeros((100, 4))
    result = annealed_step(start, np.zeros(100), random_walk(0.3), counted("full", full),
                           np.random.default_rng(3), layers=5, coarse=counted("coarse", coarse),
                           coarse_layers=3)
    assert used == ["coarse"] * 3 + ["full"] * 2
    # the final weights are the full likelihood's, tempered by the last exponent
    expected = normalise_log_weights(result.betas[-1] * full(result.particles))
    np.testing.assert_allclose(result.logw, expected)
    # without coarse layers the step is the plain annealed step, draw for draw
    plain = annealed_step(start, np.zeros(100), random_walk(0.3), full,
                          np.random.default_rng(3), layers=5)
    same = annealed_step(start, np.zeros(100), random_walk(0.3), full,
                         np.random.default_rng(3), layers=5, coarse=coarse, coarse_layers=0)
    np.testing.assert_array_equal(same.particles, plain.particles)
    with pytest.raises(ValueError, match="coarse_layers"):
        annealed_step(start, np.zeros(100), random_walk(0.3), full, np.random.default_rng(3),
                      layers=5, coarse=coarse, coarse_layers=5)


def test_annealing_beats_sir_at_equal_budget_in_high_dimension():
    dim, sigma, spread = 20, 0.05, 0.3
    sir_errors, apf_errors = [], []
    for seed in range(6):
        truth = spread * np.random.default_rng(seed).standard_normal(dim)
        loglik = gaussian_log_likelihood(truth, sigma)
        sir = sir_step(
            np.zeros((1000, dim)),
            np.zeros(1000),
            random_walk(spread),
            loglik,
            np.random.default_rng(seed + 100),
        )
        apf = annealed_step(
            np.zeros((200, dim)),
            np.zeros(200),
            random_walk(spread),
            loglik,
            np.random.default_rng(seed + 100),
            layers=5,
        )
        assert sir.n_evaluations == apf.n_evaluations == 1000
        sir_errors.append(np.linalg.norm(sir.estimate - truth))
        apf_errors.append(np.linalg.norm(apf.estimate - truth))
    # measured over these seeds: SIR 1.0, annealing 0.66 (mean error, state units)
    assert np.mean(apf_errors) < 0.8 * np.mean(sir_errors)


# --- determinism ---------------------------------------------------------------------------------


@pytest.mark.parametrize("step", [sir_step, annealed_step])
def test_same_seed_same_result(step):
    def run(seed):
        rng = np.random.default_rng(seed)
        particles = rng.standard_normal((150, 5))
        loglik = gaussian_log_likelihood(np.full(5, 0.5), 0.2)
        return step(particles, rng.normal(size=150), random_walk(0.2), loglik, rng)

    a, b, c = run(11), run(11), run(12)
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.logw, b.logw)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    assert a.betas == b.betas
    assert a.ess == b.ess
    assert not np.array_equal(a.particles, c.particles)


def test_pairwise_sum_has_numpy_bits():
    """The compiled sum adds in NumPy's pairwise order: the same bits as np.sum."""
    from eetrack.fixed_order import pairwise_sum

    rng = np.random.default_rng(3)
    for n in [*range(0, 300, 7), 560, 4000, 4097, 12345]:
        a = rng.random(n) * rng.choice([1e-6, 1.0, 1e9])
        assert 0.0 + pairwise_sum(a, 0, n) == np.sum(a)
        if n > 20:
            assert 0.0 + pairwise_sum(a, 5, n - 9) == np.sum(a[5:n - 4])


def _numpy_annealing_exponent(loglik, survival, tol=1e-6):
    """The bisection of annealing_exponent written with NumPy (its pre-compiled form)."""
    n = loglik.shape[0]
    finite = loglik[np.isfinite(loglik)]
    spread = float(finite.max() - finite.min())
    shifted = finite - finite.max()

    def rate(beta):
        w = np.array([math.exp(v) for v in beta * shifted])
        return float(w.sum() ** 2 / np.sum(w * w)) / n

    lo, hi = 0.0, 1.0 / spread
    while rate(hi) >= survival:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        beta = 0.5 * (lo + hi)
        alpha = rate(beta)
        if abs(alpha - survival) <= tol:
            return beta
        lo, hi = (beta, hi) if alpha > survival else (lo, beta)
    return 0.5 * (lo + hi)


def test_annealing_exponent_has_the_bits_of_the_numpy_bisection():
    rng = np.random.default_rng(4)
    for n in (9, 100, 560, 3000):
        for scale in (0.5, 30.0, 4e4):
            loglik = -rng.gamma(2.0, scale, n)
            loglik[rng.permutation(n)[:n // 5]] = -np.inf  # 80 % possible particles
            for survival in (0.3, 0.5, 0.7):
                assert (filters.annealing_exponent(loglik, survival)
                        == _numpy_annealing_exponent(loglik, survival))
