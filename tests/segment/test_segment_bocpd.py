"""The numpy BOCPD filter: posterior rows, detection of known changes, stationary noise."""

from __future__ import annotations

import numpy as np
import pytest

from stages.segment import bocpd
from stages.segment.detectors import best_subset

SETTINGS = {
    "hazard_lambda": 100.0,
    "kappa": 0.1,
    "alpha": 1.0,
    "variance_scale": 1.0,
    "min_size": 3,
    "max_lag": 25,
}


def test_posterior_rows_are_distributions_over_feasible_run_lengths() -> None:
    rng = np.random.default_rng(0)
    signal = rng.normal(size=(60, 3))
    posterior = bocpd.run_length_posterior(signal, 20.0, bocpd.NormalGammaPrior(beta=1.0))
    assert posterior.shape == (61, 61)
    np.testing.assert_allclose(posterior.sum(axis=1), 1.0, atol=1e-9)
    assert np.allclose(np.triu(posterior, k=1), 0.0)  # run length never exceeds elapsed steps


def test_single_column_first_step_matches_closed_form() -> None:
    # After one observation: P(r_1 = 0) is the hazard, whatever the predictive.
    posterior = bocpd.run_length_posterior(np.array([[0.7]]), 10.0, bocpd.NormalGammaPrior())
    assert posterior[1, 0] == pytest.approx(0.1)
    assert posterior[1, 1] == pytest.approx(0.9)


def test_detects_mean_and_variance_changes() -> None:
    rng = np.random.default_rng(1)
    signal = np.concatenate(
        [rng.normal(0, 1, (100, 5)), rng.normal(2, 1, (80, 5)), rng.normal(-1, 0.3, (120, 5))]
    )
    found = bocpd.detect(signal, threshold=0.5, n_bkps=None, **SETTINGS)
    assert len(found) == 2
    assert abs(found[0] - 100) <= 2 and abs(found[1] - 180) <= 2


def test_weak_change_in_many_columns_is_confirmed_with_lag() -> None:
    rng = np.random.default_rng(2)
    signal = rng.normal(size=(400, 64))
    signal[250:] += 0.8
    found = bocpd.detect(signal, threshold=0.5, n_bkps=None, **SETTINGS)
    assert len(found) == 1 and abs(found[0] - 250) <= 2


def test_stationary_noise_and_short_inputs_give_nothing() -> None:
    rng = np.random.default_rng(3)
    assert bocpd.detect(rng.normal(size=(300, 8)), threshold=0.5, n_bkps=None, **SETTINGS) == []
    assert bocpd.detect(rng.normal(size=(5, 2)), threshold=0.5, n_bkps=None, **SETTINGS) == []
    assert bocpd.detect(np.zeros((50, 0)), threshold=0.5, n_bkps=None, **SETTINGS) == []


def test_peak_picking_respects_spacing_and_count() -> None:
    prob = np.zeros(50)
    prob[[10, 11, 12, 30, 45]] = [0.9, 0.95, 0.8, 0.7, 0.99]
    assert bocpd.pick_peaks(prob, min_size=3, threshold=0.5, n_bkps=None) == [11, 30, 45]
    assert bocpd.pick_peaks(prob, min_size=6, threshold=0.5, n_bkps=None) == [
        11,
        30,
    ]  # 45: too near the end
    assert bocpd.pick_peaks(prob, min_size=3, threshold=None, n_bkps=1) == [45]


def test_best_subset_keeps_the_strongest_changes() -> None:
    signal = np.concatenate([np.zeros(30), np.full(30, 5.0), np.full(30, 5.3), np.zeros(30)])[
        :, None
    ]
    assert best_subset(signal, [30, 60, 90], 2) == [30, 90]
    assert best_subset(signal, [30, 60, 90], 5) == [30, 60, 90]
    assert best_subset(signal, [30, 60, 90], 0) == []
