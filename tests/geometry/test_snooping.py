"""Data snooping: critical values, redundancy numbers, standardized residuals (Eq. 2.28)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from spg.errors import InputError
from spg.geometry.lsq import linear_lsq
from spg.geometry.snooping import critical_value, snoop

from .test_lsq import _line_fit


def test_critical_values():
    assert critical_value(0.001) == pytest.approx(3.2905, abs=1e-4)
    # Pope's tau: tau_c = sqrt(f) t / sqrt(f - 1 + t^2) with t from Student's t (f - 1 dof).
    f = 20
    t = stats.t.ppf(1 - 0.0005, f - 1)
    assert critical_value(0.001, f) == pytest.approx(math.sqrt(f) * t / math.sqrt(f - 1 + t * t))
    assert critical_value(0.001, 1) == math.inf
    # tau approaches the normal quantile for many degrees of freedom.
    assert critical_value(0.001, 100000) == pytest.approx(critical_value(0.001), rel=1e-3)
    with pytest.raises(InputError):
        critical_value(1.5)


def test_redundancy_numbers_sum_to_dof_and_match_full_qvv():
    rng = np.random.default_rng(10)
    A, l, _ = _line_fit(rng)
    p = rng.uniform(0.5, 2.0, A.shape[0])
    res = linear_lsq(A, l, p)
    s = snoop(A, res.residuals, p, res.sigma0)
    assert s.redundancy.sum() == pytest.approx(res.dof)
    P = np.diag(p)
    Q_vv = np.linalg.inv(P) - A @ np.linalg.inv(A.T @ P @ A) @ A.T
    np.testing.assert_allclose(s.redundancy, np.diag(Q_vv @ P), rtol=1e-9)
    np.testing.assert_allclose(s.w, res.residuals / (res.sigma0 * np.sqrt(np.diag(Q_vv))))
    full = snoop(A, res.residuals, P, res.sigma0, cofactor=res.cofactor)
    np.testing.assert_allclose(full.w, s.w, rtol=1e-9)
    np.testing.assert_allclose(full.redundancy, s.redundancy, rtol=1e-9)
    assert "Pope" in s.test


def test_snooping_finds_the_blunder_first():
    rng = np.random.default_rng(11)
    A, l, _ = _line_fit(rng, m=40, sigma=0.1)
    l = l.copy()
    l[17] += 1.5
    res = linear_lsq(A, l)
    s = snoop(A, res.residuals, None, res.sigma0)
    assert s.suspects and s.suspects[0] == 17
    mags = [abs(s.w[i]) for i in s.suspects]
    assert mags == sorted(mags, reverse=True)
    baarda = snoop(A, res.residuals, None, res.sigma0, a_priori_sigma=0.1)
    assert baarda.suspects[0] == 17
    assert baarda.critical == pytest.approx(3.29, abs=0.01)
    assert "Baarda" in baarda.test


def test_clean_data_has_no_suspects_and_unredundant_observation_is_untested():
    rng = np.random.default_rng(12)
    A, l, _ = _line_fit(rng, m=40, sigma=0.1)
    res = linear_lsq(A, l)
    assert snoop(A, res.residuals, None, res.sigma0).suspects == []
    # An extra unknown that only one observation sees: that observation has r = 0.
    A2 = np.column_stack([A, np.eye(40)[:, 5]])
    res2 = linear_lsq(A2, l)
    s2 = snoop(A2, res2.residuals, None, res2.sigma0)
    assert s2.redundancy[5] == pytest.approx(0.0, abs=1e-9)
    assert s2.w[5] == 0.0
