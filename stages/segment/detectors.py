"""Change-point detectors behind one signature: ``detector(signal, min_size) -> [steps]``.

A detector gets one parent segment's scaled signal (steps x columns) and returns the inner
change points (0 < b < n, sorted, every resulting segment at least ``min_size`` long).
Owns the translation of the manifest's per-level settings into ruptures calls and into
the BOCPD filter, the data-driven stopping rules (``criterion``: the BIC penalty and the
elbow of the cost curve), and the guards every detector shares (too short, no columns,
asking for more change points than fit).

The BIC (Schwarz 1978; for change points in the mean Yao 1988, "Estimating the number of
change-points via Schwarz' criterion", Statistics & Probability Letters 6) charges each
change point ``(d + 1) log n`` in units of the noise variance: ``d`` new segment means plus
its location, ``n`` steps. The elbow is the "kneedle" point (Satopaa et al. 2011, "Finding
a 'Kneedle' in a Haystack", ICDCS workshops): on the optimal cost against the number of
change points, both scaled to [0, 1], the count farthest below the chord from none to the
BIC's count.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import ruptures as rpt
from ruptures.exceptions import BadSegmentationParameters

from stages.segment import bocpd
from stages.segment.config import (
    BocpdLevel,
    BocpdSegmentConfig,
    RupturesLevel,
    RupturesSegmentConfig,
)
from stages.segment.levels import NoiseFrom

Detector = Callable[[np.ndarray, int], list[int]]

KERNEL_OF_COST = {"l2": "linear", "linear": "linear", "rbf": "rbf", "cosine": "cosine"}


FLAT_EPS = 1e-9


def is_flat(signal: np.ndarray) -> bool:
    """No channel varies: nothing to split (an n_bkps rule would otherwise cut anywhere)."""
    return (
        signal.shape[1] == 0 or len(signal) == 0 or float(np.ptp(signal, axis=0).max()) <= FLAT_EPS
    )


def max_feasible_bkps(n: int, min_size: int) -> int:
    return max(n // min_size - 1, 0)


def clean_breakpoints(bkps: list[int], n: int, min_size: int) -> list[int]:
    """Inner, sorted, unique, and no segment shorter than min_size (drop offenders)."""
    inner = sorted({int(b) for b in bkps if 0 < b < n})
    kept: list[int] = []
    for b in inner:
        if b - (kept[-1] if kept else 0) >= min_size and n - b >= min_size:
            kept.append(b)
    return kept


def best_subset(signal: np.ndarray, candidates: list[int], k: int) -> list[int]:
    """The ``k`` candidates whose segmentation has the least squared error (exact DP).

    Squared error of a segment from cumulative sums, O(1) each; O(k m^2) for m candidates.
    """
    candidates = sorted(candidates)
    if k >= len(candidates):
        return candidates
    if k <= 0:
        return []
    n = len(signal)
    csum = np.vstack([np.zeros(signal.shape[1]), np.cumsum(signal, axis=0)])
    csq = np.concatenate([[0.0], np.cumsum((signal**2).sum(axis=1))])

    def sse(a: int, b: int) -> float:
        total = csum[b] - csum[a]
        return float(csq[b] - csq[a] - total @ total / (b - a))

    points = [0, *candidates, n]
    m = len(points)
    inf = float("inf")
    # cost[j][i]: best error of [0, points[i]) cut at j chosen candidates, the last at points[i].
    cost = np.full((k + 1, m), inf)
    back = np.zeros((k + 1, m), dtype=int)
    cost[0, 0] = 0.0
    for j in range(1, k + 1):
        for i in range(1, m - 1):
            options = [cost[j - 1, h] + sse(points[h], points[i]) for h in range(i)]
            h = int(np.argmin(options))
            cost[j, i], back[j, i] = options[h], h
    finals = [cost[k, i] + sse(points[i], n) for i in range(m - 1)]
    i = int(np.argmin(finals))
    chosen = []
    for j in range(k, 0, -1):
        chosen.append(points[i])
        i = back[j, i]
    return sorted(chosen)


def noise_variances(signal: np.ndarray) -> np.ndarray:
    """Per channel, the noise variance a change is weighed against.

    From first differences, robust to the few level shifts (sigma = median |diff| x 1.4826
    / sqrt 2 for Gaussian noise). A channel whose differences are mostly zero (an indicator,
    a held command) has no measurable noise; it gets the largest variance a two-valued
    signal can have, (range / 2) ** 2, so that only long runs count as changes.
    """
    return _noise(signal)[0]


def _noise(signal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`noise_variances` and which channels' noise could be measured."""
    if len(signal) < 2:
        return np.zeros(signal.shape[1]), np.zeros(signal.shape[1], dtype=bool)
    sigma = np.median(np.abs(np.diff(signal, axis=0)), axis=0) * 1.4826 / np.sqrt(2.0)
    measured = sigma > FLAT_EPS
    return np.where(measured, sigma**2, (np.ptp(signal, axis=0) / 2.0) ** 2), measured


def bic_penalty(signal: np.ndarray, noise_from: NoiseFrom = "every_channel") -> float:
    """The Schwarz penalty of one change point on the l2 cost of ``signal`` (steps x d).

    ``noise_from="measured_channels"`` averages the noise variance over the channels whose
    noise can be measured only (every channel when none can): a channel silenced for most
    of a segment (``only_while``) then does not charge its whole burst as noise.
    """
    n, d = signal.shape
    variances, measured = _noise(signal)
    if noise_from == "measured_channels" and measured.any():
        variances = variances[measured]
    return float((d + 1) * np.log(n) * variances.mean())


def knee(costs: list[float]) -> int:
    """The elbow of a decreasing cost curve ``costs[k]`` (k = 0..K change points)."""
    c = np.asarray(costs, dtype=float)
    top = len(c) - 1
    if top <= 1 or c[0] <= c[-1]:
        return top
    x = np.arange(top + 1) / top
    y = (c - c[-1]) / (c[0] - c[-1])
    below_chord = 1.0 - x - y
    return int(np.argmax(below_chord)) if below_chord.max() > FLAT_EPS else top


def criterion_breakpoints(
    signal: np.ndarray,
    criterion: str,
    min_size: int,
    jump: int,
    noise_from: NoiseFrom = "every_channel",
) -> list[int]:
    """Change points whose number the data chooses (exact l2 segmentation, linear kernel)."""
    n = len(signal)
    model = rpt.KernelCPD(kernel="linear", min_size=min_size, jump=jump).fit(signal)
    penalty = bic_penalty(signal, noise_from)
    bkps = clean_breakpoints(model.predict(pen=penalty), n, min_size)
    if criterion == "bic" or len(bkps) <= 1:
        return bkps
    costs = [model.cost.sum_of_costs([n])]
    costs += [model.cost.sum_of_costs(model.predict(n_bkps=k)) for k in range(1, len(bkps) + 1)]
    chosen = knee(costs)
    return clean_breakpoints(model.predict(n_bkps=chosen), n, min_size) if chosen else []


def ruptures_breakpoints(
    signal: np.ndarray,
    *,
    algorithm: str,
    cost: str,
    jump: int,
    min_size: int,
    penalty: float | None,
    n_bkps: int | None,
    window_width: int = 20,
    criterion: str | None = None,
    noise_from: NoiseFrom = "every_channel",
) -> list[int]:
    """Inner change points from one ruptures algorithm; [] when nothing can be split."""
    n = len(signal)
    if n < 2 * min_size or n_bkps == 0 or is_flat(signal):
        return []
    if criterion is not None:
        return criterion_breakpoints(signal, criterion, min_size, jump, noise_from)
    if n_bkps is not None:
        n_bkps = min(n_bkps, max_feasible_bkps(n, min_size))
    if algorithm == "kernelcpd":
        model = rpt.KernelCPD(kernel=KERNEL_OF_COST[cost], min_size=min_size, jump=jump)
    elif algorithm == "window":
        width = min(window_width, n - (n % 2))  # ruptures needs width < n and even halves
        if width < 2 * min_size:
            return []
        model = rpt.Window(width=width, model=cost, min_size=min_size, jump=jump)
    else:
        cls = {"pelt": rpt.Pelt, "binseg": rpt.Binseg, "bottomup": rpt.BottomUp, "dynp": rpt.Dynp}[
            algorithm
        ]
        model = cls(model=cost, min_size=min_size, jump=jump)
    model.fit(signal)
    try:
        if n_bkps is not None:
            bkps = model.predict(n_bkps=n_bkps)
        else:
            bkps = model.predict(pen=penalty)
    except BadSegmentationParameters:
        return []
    return clean_breakpoints(bkps, n, min_size)


def ruptures_detector(config: RupturesSegmentConfig, level: RupturesLevel) -> Detector:
    def detect(signal: np.ndarray, min_size: int) -> list[int]:
        return ruptures_breakpoints(
            signal,
            algorithm=level.algorithm or config.algorithm,
            cost=level.cost or config.cost,
            jump=config.jump,
            min_size=min_size,
            penalty=level.penalty,
            n_bkps=level.n_bkps,
            window_width=config.window_width,
            criterion=level.criterion,
            noise_from=level.noise_from,
        )

    return detect


def bocpd_detector(config: BocpdSegmentConfig, level: BocpdLevel) -> Detector:
    """BOCPD peaks above the threshold; with n_bkps, the best n_bkps of the peaks above
    ``config.candidate_threshold`` by squared error (change probabilities saturate at 1 on
    clean signals, so ranking by probability alone cannot tell strong changes apart)."""

    def detect(signal: np.ndarray, min_size: int) -> list[int]:
        if is_flat(signal):
            return []
        threshold = level.threshold if level.n_bkps is None else config.candidate_threshold
        bkps = bocpd.detect(
            signal,
            hazard_lambda=level.hazard_lambda,
            kappa=config.prior_kappa,
            alpha=config.prior_alpha,
            variance_scale=level.variance_scale,
            min_size=min_size,
            max_lag=config.max_lag,
            threshold=threshold,
            n_bkps=None,
        )
        bkps = clean_breakpoints(bkps, len(signal), min_size)
        if level.n_bkps is not None:
            bkps = best_subset(signal, bkps, level.n_bkps)
        return bkps

    return detect
