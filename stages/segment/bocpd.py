"""Bayesian online change-point detection (Adams and MacKay 2007), vectorized in numpy.

Model: within a segment every column is Gaussian with unknown mean and precision under a
Normal-Gamma prior, columns independent given the segment (a diagonal model, so 60+
columns cost no matrix inversions); the run length (steps since the last change) follows
a constant hazard ``1 / hazard_lambda``. The filter keeps the run-length posterior
``P(r_t | x_1..x_t)`` and the Normal-Gamma statistics of every run length, updated in
O(t x d) per step with the Student-t predictive.

Change points are read with a lag: the probability that a segment began at step ``s`` is
the largest ``P(r_{s+lag} = lag | x_1..x_{s+lag})`` over lags from ``min_size`` to
``max_lag``, i.e. once enough later observations have been seen; peaks of that curve, at
least ``min_size`` apart, are the change points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln

PRUNE_LOG_PROB = -300.0
"""Log-probability under which a run length is dropped. Deliberately tiny: a run that just
started after a change pays for its first, prior-predicted point before its evidence
accumulates, and a tighter cut (say 1e-12) kills the true run at birth."""


@dataclass(frozen=True)
class NormalGammaPrior:
    """Normal-Gamma prior per column; ``beta`` may be one value or one per column."""

    mu: float = 0.0
    kappa: float = 0.1
    alpha: float = 1.0
    beta: float | np.ndarray = 0.1


def noise_variance(signal: np.ndarray, floor: float = 1e-6) -> np.ndarray:
    """Per-column variance of the noise, from the median absolute first difference.

    Robust to the level shifts that separate segments (they are few among the differences),
    so it estimates the spread *within* segments, which is what the prior should expect.
    """
    if len(signal) < 3:
        return np.full(signal.shape[1], 1.0)
    sigma = np.median(np.abs(np.diff(signal, axis=0)), axis=0) * 1.4826 / np.sqrt(2.0)
    return np.maximum(sigma**2, floor)


def run_length_posterior(
    signal: np.ndarray, hazard_lambda: float, prior: NormalGammaPrior
) -> np.ndarray:
    """``R[t, r] = P(r_t = r | x_0..x_{t-1})`` for t = 0..n (row 0 is the start, r_0 = 0).

    ``signal`` is (n, d); a (n + 1, n + 1) lower-triangular matrix is returned.
    """
    n, d = signal.shape
    log_h = np.log(1.0 / hazard_lambda)
    log_1mh = np.log1p(-1.0 / hazard_lambda)
    posterior = np.zeros((n + 1, n + 1))
    posterior[0, 0] = 1.0

    # Statistics per live run length (rows) and column; index 0 is the shortest run.
    run_lengths = np.zeros(1, dtype=np.int64)
    log_r = np.zeros(1)
    mu = np.full((1, d), prior.mu)
    kappa = np.full((1, 1), prior.kappa)
    alpha = np.full((1, 1), prior.alpha)
    prior_beta = np.broadcast_to(np.asarray(prior.beta, dtype=float), (d,))
    beta = prior_beta[None, :].copy()
    half_log_pi = 0.5 * np.log(np.pi)

    for t in range(n):
        x = signal[t]
        # Student-t predictive, df = 2 alpha, scale^2 = beta (kappa + 1) / (alpha kappa).
        scale2 = beta * (kappa + 1.0) / (alpha * kappa)
        z = (x - mu) ** 2 / (2.0 * alpha * scale2)
        log_pred = (
            gammaln(alpha + 0.5)
            - gammaln(alpha)
            - half_log_pi
            - 0.5 * np.log(2.0 * alpha * scale2)
            - (alpha + 0.5) * np.log1p(z)
        ).sum(axis=1)
        joint = log_r + log_pred
        log_growth = joint + log_1mh
        log_change = np.logaddexp.reduce(joint + log_h)
        log_r = np.concatenate([[log_change], log_growth])
        log_r -= np.logaddexp.reduce(log_r)
        run_lengths = np.concatenate([[0], run_lengths + 1])

        # Normal-Gamma update of every run with x, the new run starts from the prior.
        new_mu = (kappa * mu + x) / (kappa + 1.0)
        new_beta = beta + kappa * (x - mu) ** 2 / (2.0 * (kappa + 1.0))
        mu = np.concatenate([np.full((1, d), prior.mu), new_mu])
        beta = np.concatenate([prior_beta[None, :], new_beta])
        kappa = np.concatenate([[[prior.kappa]], kappa + 1.0])
        alpha = np.concatenate([[[prior.alpha]], alpha + 0.5])

        alive = log_r > PRUNE_LOG_PROB
        alive[0] = True
        if not alive.all():
            run_lengths, log_r = run_lengths[alive], log_r[alive]
            mu, beta, kappa, alpha = mu[alive], beta[alive], kappa[alive], alpha[alive]
        posterior[t + 1, run_lengths] = np.exp(log_r)
    return posterior


def change_probability(posterior: np.ndarray, min_lag: int, max_lag: int) -> np.ndarray:
    """``p[s]`` = probability that a segment starts at step s, judged after the evidence.

    ``max over lag in [min_lag, max_lag] of P(r_{s+lag} = lag | x_0..x_{s+lag-1})``: a weak
    change is only confirmed some steps after it happened, and the filter's belief at that
    later time is what counts. Steps near the end use the lags that exist.
    """
    n = posterior.shape[0] - 1
    prob = np.zeros(n)
    for lag in range(max(min_lag, 1), max(max_lag, min_lag, 1) + 1):
        starts = np.arange(1, n - lag + 1)
        if len(starts) == 0:
            break
        prob[starts] = np.maximum(prob[starts], posterior[starts + lag, lag])
    # The last steps cannot be judged with min_lag; give them what the end of the log says.
    for s in range(max(1, n - max(min_lag, 1) + 1), n):
        prob[s] = max(prob[s], posterior[n, n - s])
    return prob


def pick_peaks(
    prob: np.ndarray, min_size: int, threshold: float | None, n_bkps: int | None
) -> list[int]:
    """Most probable change points first, each at least ``min_size`` from the others and ends.

    ``threshold``: keep peaks at or above it; ``n_bkps``: keep at most that many.
    """
    n = len(prob)
    order = np.argsort(-prob, kind="stable")
    chosen: list[int] = []
    for s in order:
        p = prob[s]
        if p <= 0 or (threshold is not None and p < threshold):
            break
        if n_bkps is not None and len(chosen) >= n_bkps:
            break
        if s < min_size or n - s < min_size:
            continue
        if all(abs(int(s) - c) >= min_size for c in chosen):
            chosen.append(int(s))
    return sorted(chosen)


def detect(
    signal: np.ndarray,
    *,
    hazard_lambda: float,
    kappa: float,
    alpha: float,
    variance_scale: float,
    min_size: int,
    max_lag: int,
    threshold: float | None,
    n_bkps: int | None,
) -> list[int]:
    """Inner change points of ``signal`` (n, d): steps where a new segment starts.

    The prior expects a within-segment variance of ``variance_scale`` times each column's
    noise variance (estimated from this signal), with the weight of ``alpha`` pseudo-counts.
    """
    n = len(signal)
    if n < 2 * min_size or signal.shape[1] == 0:
        return []
    beta = alpha * variance_scale * noise_variance(signal)
    prior = NormalGammaPrior(mu=0.0, kappa=kappa, alpha=alpha, beta=beta)
    # The prior mean is 0: centre the segment so a new run's first point is not a surprise
    # merely because the whole parent segment sits away from 0.
    posterior = run_length_posterior(signal - signal.mean(axis=0), hazard_lambda, prior)
    prob = change_probability(posterior, min_lag=min_size, max_lag=max_lag)
    return pick_peaks(prob, min_size, threshold, n_bkps)
