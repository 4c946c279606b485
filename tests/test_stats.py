"""The statistics of the change in exploration length: against scipy, and what they conclude."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from safex_cli.report.stats import conclusion, exploration_stats, iqm, prob_improvement


def test_prob_improvement_is_mann_whitney_u_over_nm():
    rng = np.random.default_rng(0)
    x, y = rng.integers(0, 5, 7).astype(float), rng.integers(0, 5, 9).astype(float)  # ties
    u = stats.mannwhitneyu(x, y).statistic
    assert prob_improvement(x, y) == pytest.approx(u / (7 * 9))
    # vectorised over bootstrap replicates
    xs, ys = rng.random((4, 7)), rng.random((4, 9))
    expected = [stats.mannwhitneyu(a, b).statistic / 63 for a, b in zip(xs, ys, strict=True)]
    np.testing.assert_allclose(prob_improvement(xs, ys), expected)


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm(np.arange(8.0)) == pytest.approx(np.mean([2, 3, 4, 5]))
    assert iqm([1.0, 1.0, 1.0, 100.0]) == pytest.approx(1.0)  # an outlier does not move it


def _per_run(plain: dict[str, list[float]], safe: dict[str, list[float]]) -> pd.DataFrame:
    rows = []
    for safety, data in ((False, plain), (True, safe)):
        for task, lengths in data.items():
            for seed, length in enumerate(lengths):
                rows.append(
                    {"task": task, "algo": "sac", "safety": safety, "seed": seed,
                     "acc_reward": 0.0, "exp_length": length, "task_length": 0.0}
                )  # fmt: skip
    return pd.DataFrame(rows)


def _overall(plain, safe) -> pd.Series:
    s = exploration_stats(_per_run(plain, safe), n_boot=2000)
    return s[s.task == "all"].iloc[0]


def test_a_clear_gain_is_detected_and_compared_with_the_paper():
    rng = np.random.default_rng(1)
    plain = {t: list(100 + 5 * rng.standard_normal(8)) for t in ("hopper", "walker2d")}
    safe = {t: [1.6 * v for v in plain[t]] for t in plain}
    row = _overall(plain, safe)
    assert row.change_pct == pytest.approx(60.0)
    assert row.ci_low > 40 and row.prob_improvement == 1.0 and row.iqm_safety > row.iqm_plain
    # the paper's changes for these tasks: hopper +60.2%, walker2d +6.3%
    assert row.paper_change_pct == pytest.approx(50 * (386 / 241 + 438 / 412 - 2))
    assert conclusion(row).startswith("SAC: the safety model lengthens exploration, +60.0%")


def test_no_change_and_the_seeds_a_paper_sized_change_would_need():
    plain = {"hopper": [70.0, 130, 100, 90]}
    safe = {"hopper": [95.0, 105, 80, 125]}
    row = _overall(plain, safe)
    assert row.ci_low < 0 < row.ci_high
    # the interval's half-width shrinks as 1/sqrt(seeds): the seeds that bring the standard
    # error down to the paper's +60.2% / 2.8
    se = (row.ci_high - row.ci_low) / (2 * 1.96)
    assert row.seeds_needed == pytest.approx(4 * (2.8 * se / row.paper_change_pct) ** 2, rel=0.3)
    text = conclusion(row)
    assert text.startswith("SAC: no detectable change in exploration length")
    assert f"about {int(row.seeds_needed)}" in text and "the paper's size" in text


def test_a_tiny_variance_still_needs_two_seeds_per_variant():
    row = _overall({"hopper": [100.0, 101, 99, 100]}, {"hopper": [100.0, 99, 101, 100]})
    assert row.seeds_needed == 2  # the formula alone says 1, which shows no variance


def test_a_shorter_exploration_is_called_the_opposite_of_the_paper():
    plain = {"hopper": [100.0, 102, 98, 101, 99]}
    safe = {"hopper": [80.0, 82, 78, 81, 79]}
    row = _overall(plain, safe)
    assert row.ci_high < 0 and row.prob_improvement == 0.0
    assert "shortens exploration" in conclusion(row) and "the opposite of" in conclusion(row)
