"""The statistics of the change in exploration length: against scipy, and what they conclude."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from safex_cli.report.stats import (
    combine,
    compare_arms,
    conclusion,
    dunnett_critical,
    exploration_stats,
    holm,
    iqm,
    paired,
    pct,
    permutation_p,
    power,
    prob_improvement,
    seeds_needed,
    unpaired,
    waiting_runs,
)
from tests.conftest import one_sentence_error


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


def test_a_cells_bootstrap_does_not_move_when_another_cell_gains_a_seed_or_is_added():
    """Each cell draws its resamples from its own stream: Humanoid's interval is the same whether
    Hopper (sorted before it) has 1 seed, 2 seeds or no runs at all, or another algorithm's
    cells come first; a different seed of the report does move it."""
    rng = np.random.default_rng(3)
    humanoid = list(rng.normal(240, 30, 5)), list(rng.normal(260, 30, 5))
    cols = ["boot_low", "boot_high", "poi_low", "poi_high"]

    def humanoid_row(hopper_seeds: int, seed: int = 0, other_algo: bool = False) -> pd.Series:
        plain, safe = {"humanoid": humanoid[0]}, {"humanoid": humanoid[1]}
        if hopper_seeds:
            plain["hopper"] = list(rng.normal(300, 50, hopper_seeds))
            safe["hopper"] = list(rng.normal(330, 50, hopper_seeds))
        per_run = _per_run(plain, safe)
        if other_algo:
            l2e = _per_run({"humanoid": [30.0, 35.0]}, {"humanoid": [40.0, 31.0]})
            per_run = pd.concat([l2e.assign(algo="l2e"), per_run], ignore_index=True)
        gain = exploration_stats(per_run, n_boot=400, seed=seed)
        return gain[(gain.algo == "sac") & (gain.task == "humanoid")].iloc[0][cols].rename(None)

    alone = humanoid_row(0)
    for hopper_seeds in (1, 2):
        pd.testing.assert_series_equal(humanoid_row(hopper_seeds), alone)
    pd.testing.assert_series_equal(humanoid_row(2, other_algo=True), alone)
    assert not humanoid_row(0, seed=1).equals(alone)


def test_one_seed_has_no_standard_deviation_in_the_summary():
    """A row with one seed has no spread: table1.csv leaves its std empty, not 0."""
    from safex_cli.report.metrics import summary_table

    summary = summary_table(_per_run({"hopper": [100.0, 120.0]}, {"hopper": [130.0]}))
    plain, safe = (summary[summary.safety == s].iloc[0] for s in (False, True))
    assert plain.exp_length_std == pytest.approx(np.std([100.0, 120.0], ddof=1))
    assert math.isnan(safe.exp_length_std) and safe.seeds == 1
    assert ",," in summary.to_csv(index=False).splitlines()[2]  # written empty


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
    assert row.ci_low < 0 < row.ci_high and row.primary == "unpaired"
    text = conclusion(row)
    assert text.startswith("SAC: no detectable change in exploration length")
    assert "Welch t interval" in text
    assert f"about {int(row.seeds_needed)}" in text and "the paper's size" in text


def test_one_seed_per_arm_gives_its_change_and_says_there_is_no_interval():
    """With one seed an arm there is no spread: the sentence and the table give the change and
    no interval, never 'nan', and say nothing of the paper's change being inside it."""
    from safex_cli.report.render import stats_lines

    row = _overall({"hopper": [100.0]}, {"hopper": [110.0]})
    assert math.isnan(row.ci_low) and row.change_pct == pytest.approx(10.0)
    assert conclusion(row) == (
        "SAC: +10.0% in exploration length, with no interval (1 task, 1 seed per variant: an "
        "interval needs at least 2)."
    )
    text = "\n".join(
        stats_lines(
            exploration_stats(_per_run({"hopper": [100.0]}, {"hopper": [110.0]}), n_boot=200)
        )
    )
    assert "+10.0% [no interval]" in text and "nan" not in text and "inside" not in text


def test_a_task_with_one_seed_is_left_out_of_the_pooled_row_and_of_holms_family():
    """A task still at one seed per variant beside one at five: the over-task row is the
    five-seed task's own paired analysis and says the other was left out, and the one-seed
    row, which makes no statement, does not enlarge Holm's family."""
    from safex_cli.report.stats import per_task_claims

    rng = np.random.default_rng(7)
    base = list(rng.normal(240, 20, 5))
    plain = {"humanoid": base, "idp": [282.2]}
    safe = {"humanoid": [v * rng.normal(1.0, 0.05) for v in base], "idp": [281.9]}
    per_run = _per_run(plain, safe)
    per_run["crn"] = True
    gain = exploration_stats(per_run, n_boot=300)
    humanoid, idp, pooled = (gain[gain.task == t].iloc[0] for t in ("humanoid", "idp", "all"))
    assert pooled.tasks == 1 and pooled.seeds == 5 and pooled.left_out == "idp"
    assert pooled.primary == "paired" and pooled.paired_low == pytest.approx(humanoid.paired_low)
    assert humanoid.p_holm == pytest.approx(humanoid.p_primary) and humanoid.holm_family == 1
    assert math.isnan(idp.p_holm) and idp.holm_family == 0
    said = conclusion(pooled)
    assert "no interval" not in said and "idp left out, with 1 seed per variant" in said
    assert "(1 task, 5 seeds per variant, paired by seed" in said
    # once the other task has 2 seeds it is pooled, and the sentence gives both seed counts
    per_run = _per_run({**plain, "idp": [282.2, 285.5]}, {**safe, "idp": [281.9, 285.4]})
    per_run["crn"] = True
    both = exploration_stats(per_run, n_boot=300)
    pooled = both[both.task == "all"].iloc[0]
    assert pooled.tasks == 2 and pooled.left_out == "" and pooled.holm_family == 1
    assert "(2 tasks, 2 to 5 seeds per variant, paired by seed" in conclusion(pooled)
    assert per_task_claims(gain[gain.task != "all"]).startswith(
        "Per task, Holm's adjustment over the 1 algorithm-task statement (1 more, with 1 seed"
    )
    assert (both[both.task != "all"].holm_family == 2).all()


def test_a_tiny_variance_still_needs_two_seeds_per_variant():
    row = _overall({"hopper": [100.0, 101, 99, 100]}, {"hopper": [100.0, 99, 101, 100]})
    assert row.seeds_needed == 2  # the formula alone says 1, which shows no variance


def test_a_shorter_exploration_is_called_the_opposite_of_the_paper():
    plain = {"hopper": [100.0, 102, 98, 101, 99]}
    safe = {"hopper": [80.0, 82, 78, 81, 79]}
    row = _overall(plain, safe)
    assert row.ci_high < 0 and row.prob_improvement == 0.0
    assert "shortens exploration" in conclusion(row) and "the opposite of" in conclusion(row)


# --- intervals that cover what they claim ------------------------------------------------------


def _coverage(interval, truth: float, replicates: int, draw) -> float:
    hits = 0
    for _ in range(replicates):
        low, high = interval(*draw())
        hits += low <= truth <= high
    return hits / replicates


def _bootstrap_interval(plain, safe, n_boot=1000, rng=np.random.default_rng(7)):
    pb = plain[rng.integers(0, len(plain), (n_boot, len(plain)))].mean(1)
    sb = safe[rng.integers(0, len(safe), (n_boot, len(safe)))].mean(1)
    ratio = np.log(sb / pb)
    return pct(np.percentile(ratio, 2.5)), pct(np.percentile(ratio, 97.5))


def test_the_welch_interval_covers_95_percent_where_the_bootstrap_does_not():
    """Normal lengths, 5 seeds per arm, CV 0.1 (as the medium runs), 4000 replicates: the
    coverage's standard error is 0.35 points, so 87% and 95% are told apart."""
    rng = np.random.default_rng(0)
    truth = -5.0  # a 5% shorter exploration

    def draw():
        return rng.normal(80, 8, 5), rng.normal(76, 7.6, 5)

    welch = _coverage(lambda p, s: unpaired(p, s).interval(), truth, 4000, draw)
    boot = _coverage(_bootstrap_interval, truth, 4000, draw)
    assert 0.93 <= welch <= 0.97, welch
    assert boot < 0.91, boot  # the percentile bootstrap over 5 seeds is too narrow


def test_the_mean_over_tasks_covers_too():
    rng = np.random.default_rng(1)
    truth = 100 * (np.exp(np.mean(np.log([0.95, 1.1]))) - 1)  # the two tasks' mean log ratio

    def draw():
        return [(rng.normal(80, 8, 5), rng.normal(76, 7.6, 5)),
                (rng.normal(200, 20, 5), rng.normal(220, 22, 5))]  # fmt: skip

    def interval(cells):
        return combine([unpaired(p, s) for p, s in cells]).interval()

    covered = _coverage(lambda *cells: interval(cells), truth, 3000, draw)
    assert 0.93 <= covered <= 0.97, covered


def test_the_paired_interval_covers_on_correlated_pairs_and_is_narrower():
    """Seeds that share their random numbers: log lengths correlated 0.7 between the arms."""
    rng = np.random.default_rng(2)
    cov = 0.1**2 * np.array([[1.0, 0.7], [0.7, 1.0]])
    truth = -5.0

    def draw():
        logs = rng.multivariate_normal([np.log(80), np.log(80 * 0.95)], cov, 5)
        return np.exp(logs[:, 0]), np.exp(logs[:, 1])

    assert 0.93 <= _coverage(lambda p, s: paired(p, s).interval(), truth, 4000, draw) <= 0.97
    widths = []
    for _ in range(500):
        p, s = draw()
        widths.append([np.subtract(*f(p, s).interval()[::-1]) for f in (paired, unpaired)])
    assert np.median([a / b for a, b in widths]) < 0.75  # the power pairing buys


def test_the_permutation_p_is_exact_as_scipys_and_stratified_by_task():
    rng = np.random.default_rng(3)
    plain, safe = rng.normal(80, 8, 5), rng.normal(70, 7, 5)

    def log_ratio(s, p):
        return np.log(np.mean(s) / np.mean(p))

    ref = stats.permutation_test(
        (safe, plain), log_ratio, permutation_type="independent", n_resamples=np.inf
    )
    assert permutation_p([(plain, safe)]) == pytest.approx(ref.pvalue)
    # two tasks: 252 x 252 relabellings, enumerated; a seeded Monte-Carlo gets close to it
    other = (rng.normal(200, 20, 5), rng.normal(190, 19, 5))
    exact = permutation_p([(plain, safe), other])
    sampled = permutation_p([(plain, safe), other], draws=20_000, exact_limit=0)
    assert 0 < exact < 1 and sampled != exact
    assert sampled == pytest.approx(exact, abs=0.01)


def test_power_and_seeds_needed_agree_with_statsmodels():
    from statsmodels.stats.power import TTestIndPower, TTestPower

    cv, effect = 0.1, np.log(1.06)
    # unpaired, equal CVs: the log ratio's t test is the two-sample t test of effect / cv
    for n in (3, 5, 12, 31):
        ours = power([cv**2, cv**2], n, effect)
        theirs = TTestIndPower().power(effect / cv, nobs1=n, alpha=0.05, ratio=1.0)
        assert ours == pytest.approx(theirs, rel=1e-6)
    # paired: the one-sample t test of the per-seed log ratios
    sd = 0.07
    for n in (3, 5, 12):
        assert power([sd**2], n, effect) == pytest.approx(
            TTestPower().power(effect / sd, nobs=n, alpha=0.05), rel=1e-6
        )
    # seeds needed: the first n whose power reaches 80%
    rng = np.random.default_rng(4)
    plain, safe = rng.normal(80, 8, 5), rng.normal(78, 7.8, 5)
    n = seeds_needed([(plain, safe)], 6.0, paired_design=False)
    unit = [np.var(x, ddof=1) / np.mean(x) ** 2 for x in (safe, plain)]
    assert power(unit, n, np.log(1.06)) >= 0.8 > power(unit, n - 1, np.log(1.06))
    d = np.log(safe) - np.log(plain)
    m = seeds_needed([(plain, safe)], 6.0, paired_design=True)
    assert power([np.var(d, ddof=1)], m, np.log(1.06)) >= 0.8
    assert power([np.var(d, ddof=1)], m - 1, np.log(1.06)) < 0.8 or m == 2


def test_holm_agrees_with_statsmodels():
    from statsmodels.stats.multitest import multipletests

    p = [0.01, 0.04, 0.03, 0.2, 0.005, 0.5]
    np.testing.assert_allclose(holm(p), multipletests(p, method="holm")[1])


def test_a_whole_table_claims_only_what_survives_holms_adjustment():
    """Three algorithms on four tasks under common random numbers: one change far past any
    adjustment, one nominally significant that the 12 statements' adjustment removes; the
    adjusted p-values are statsmodels' Holm over the 12 (and over the 3 over-task rows), the
    per-task sentence names only the survivor, and an over-task change that does not survive
    is not claimed."""
    from statsmodels.stats.multitest import multipletests

    from safex_cli.report.stats import per_task_claims

    rng = np.random.default_rng(3)
    tasks = ("hopper", "humanoid", "idp", "walker2d")
    frames = []
    for algo, gain in (("sac", {"hopper": 1.5}), ("proto", {"idp": 1.045}), ("l2e", {})):
        plain = {t: list(rng.normal(100, 10, 5)) for t in tasks}
        safe = {t: [v * gain.get(t, 1.0) * rng.normal(1, 0.02) for v in plain[t]] for t in tasks}
        frames.append(_per_run(plain, safe).assign(algo=algo))
    per_run = pd.concat(frames, ignore_index=True).assign(crn=True)
    gain = exploration_stats(per_run, n_boot=200)
    per_task, overall = gain[gain.task != "all"], gain[gain.task == "all"]
    assert (per_task.primary == "paired").all() and len(per_task) == 12
    for family in (per_task, overall):
        expected = multipletests(family.paired_p, method="holm")[1]
        np.testing.assert_allclose(family.p_holm, expected)
        assert (family.holm_family == len(family)).all()
    proto_idp = per_task[(per_task.algo == "proto") & (per_task.task == "idp")].iloc[0]
    assert proto_idp.paired_low > 0 and proto_idp.p_holm >= 0.05  # nominal only
    text = per_task_claims(per_task)
    assert text.startswith("Per task, Holm's adjustment over the 12 algorithm-task statements:")
    assert "SAC on hopper: the safety model lengthens exploration" in text
    assert "Proto" not in text and "no other of the 12 survives" in text
    for _, row in overall.iterrows():
        said = conclusion(row)
        claimed = "lengthens" in said or "shortens" in said
        assert claimed == (row.p_holm < 0.05 and (row.paired_low > 0 or row.paired_high < 0))
    # an over-task change with an interval clear of 0 that does not survive (as Proto on idp
    # would be if it were its algorithm's whole evidence) is not claimed
    nominal = proto_idp.copy()
    nominal["task"], nominal["holm_family"], nominal["p_holm"] = "all", 3, 0.06
    said = conclusion(nominal)
    assert said.startswith("Proto: no change that survives Holm's adjustment over the 3 algo")
    assert "lengthens" not in said and "(adjusted p = 0.060)" in said


def test_arms_that_share_random_numbers_are_analysed_paired():
    rng = np.random.default_rng(5)
    base = rng.normal(80, 8, 6)
    per_run = _per_run({"hopper": list(base)}, {"hopper": list(base * 0.9 + rng.normal(0, 1, 6))})
    per_run["crn"] = True
    row = exploration_stats(per_run, n_boot=500).iloc[-1]
    assert row.primary == "paired" and row.correlation > 0.9
    assert row.paired_high < 0 and row.ci_low < row.paired_low  # the paired interval: narrower
    assert "paired by seed" in conclusion(row) and "shortens" in conclusion(row)
    per_run.loc[per_run.index[0], "crn"] = False  # one run drew its own numbers: not paired
    assert exploration_stats(per_run, n_boot=500).iloc[-1].primary == "unpaired"


def test_a_run_whose_twin_has_not_finished_waits_and_the_complete_seeds_stay_paired():
    """A grid in progress: seed 4's plain run has finished, its +safety twin not yet. The task
    is compared over seeds 0-3, paired, as if seed 4 had not started; without the shared
    random numbers there is no pairing to keep and every run counts (Welch)."""
    rng = np.random.default_rng(7)
    base = rng.normal(130, 15, 5)
    safe = list(base[:4] * 1.05 + rng.normal(0, 2, 4))
    per_run = _per_run({"hopper": list(base)}, {"hopper": safe}).assign(crn=True)
    assert waiting_runs(per_run).tolist() == [False] * 4 + [True] + [False] * 4
    row = exploration_stats(per_run, n_boot=500).iloc[0]
    complete = exploration_stats(per_run[per_run.seed < 4], n_boot=500).iloc[0]
    assert row.primary == "paired" and row.seeds == 4
    assert row.paired_change_pct == complete.paired_change_pct
    assert row.exp_length_plain == pytest.approx(base[:4].mean())  # not over the lone run
    drew_their_own = per_run.assign(crn=False)
    assert not waiting_runs(drew_their_own).any()
    row = exploration_stats(drew_their_own, n_boot=500).iloc[0]
    assert row.primary == "unpaired" and row.exp_length_plain == pytest.approx(base.mean())
    # no seed with both arms yet: nothing to pair, nothing waits
    assert not waiting_runs(per_run[per_run.seed == 4]).any()


def test_arms_identical_on_every_seed_get_welchs_interval_not_a_point():
    """Proto on InvertedDoublePendulum at the medium scale: both arms of every seed explored
    exactly as long. The paired interval would be [0%, 0%] with no p; Welch's is analysed."""
    lengths = [6.2, 5.9, 6.4, 6.1, 6.3]
    per_run = _per_run({"idp": lengths}, {"idp": lengths}).assign(crn=True)
    row = exploration_stats(per_run, n_boot=500).iloc[0]
    assert row.primary == "unpaired" and math.isnan(row.paired_low)
    assert row.ci_low < 0 < row.ci_high and row.p_primary == 1.0
    base, arm = _arm(lengths, crn=True), _arm(lengths, crn=True)
    shifted = _arm([x * 1.1 + 0.01 * k for k, x in enumerate(lengths)], crn=True)
    result = compare_arms(base, {"same": arm, "longer": shifted}).set_index("arm")
    assert list(result.method) == ["welch", "paired"]
    assert result.loc["same", "low"] < 0 < result.loc["same", "high"]
    assert result.loc["same", "p_adjusted"] == 1.0


# --- many arms against one baseline ------------------------------------------------------------


def _arm(lengths, crn=False, seeds=None) -> pd.DataFrame:
    seeds = list(range(len(lengths))) if seeds is None else seeds
    return pd.DataFrame({"seed": seeds, "exp_length": lengths, "crn": crn})


def test_unpaired_arms_get_dunnetts_adjusted_p_and_simultaneous_intervals():

    rng = np.random.default_rng(6)
    base = rng.normal(77, 7, 12)
    arms = {name: rng.normal(mean, 7, 5) for name, mean in (("same", 77), ("short", 60))}
    result = compare_arms(_arm(base), {k: _arm(v) for k, v in arms.items()})
    ref = stats.dunnett(*[np.log(v) for v in arms.values()], control=np.log(base), random_state=0)
    np.testing.assert_allclose(result.p_adjusted, ref.pvalue)
    assert set(result.method) == {"dunnett"}
    # the interval is the difference of mean logs +- c * its pooled standard error
    groups = [np.log(base), *[np.log(v) for v in arms.values()]]
    dof = sum(len(g) for g in groups) - len(groups)
    s2 = sum(((g - g.mean()) ** 2).sum() for g in groups) / dof
    se = np.sqrt(s2 * (1 / 5 + 1 / 12))
    diff = np.log(arms["short"]).mean() - np.log(base).mean()
    c = dunnett_critical([5, 5], 12, dof)
    assert result.low[1] == pytest.approx(100 * np.expm1(diff - c * se), rel=1e-9)
    assert result.high[1] == pytest.approx(100 * np.expm1(diff + c * se), rel=1e-9)
    # wider than the same comparison alone: the pooled-variance t interval, unadjusted
    assert c > stats.t.ppf(0.975, dof)


@pytest.mark.parametrize(
    ("arms", "dof", "table"),
    [(2, 20, 2.38), (3, 20, 2.54), (4, 20, 2.65), (2, 10, 2.57), (3, 10, 2.76), (4, 10, 2.89)],
)
def test_dunnetts_critical_value_is_the_one_in_his_tables(arms, dof, table):
    # Dunnett (1964), two-sided 95%, equal seeds in every arm and the control
    assert dunnett_critical([5] * arms, 5, dof) == pytest.approx(table, abs=0.006)


def test_dunnetts_intervals_cover_the_true_differences_95_percent_of_the_time():
    # three arms and a control of normal log lengths, all with the same mean: the intervals
    # of all three arms hold 0 together in 95% of 4000 simulated experiments (+- 1.1% is 3 sd)
    rng = np.random.default_rng(0)
    n, n0, k = 5, 8, 3
    c = dunnett_critical([n] * k, n0, k * n + n0 - k - 1)
    arms, control = rng.normal(0, 1, (4000, k, n)), rng.normal(0, 1, (4000, n0))
    s2 = (((arms - arms.mean(2, keepdims=True)) ** 2).sum((1, 2)) + control.var(1) * n0) / (
        k * n + n0 - k - 1
    )
    t = (arms.mean(2) - control.mean(1, keepdims=True)) / np.sqrt(s2 * (1 / n + 1 / n0))[:, None]
    assert np.mean(np.abs(t).max(1) <= c) == pytest.approx(0.95, abs=0.011)


def test_arms_paired_with_the_baseline_get_paired_t_tests_with_holms_adjustment():
    from statsmodels.stats.multitest import multipletests

    rng = np.random.default_rng(7)
    base = rng.normal(77, 7, 6)
    arms = {"a": base * 0.97 + rng.normal(0, 1, 6), "b": base * 0.9 + rng.normal(0, 1, 6)}
    result = compare_arms(_arm(base, True), {k: _arm(v, True) for k, v in arms.items()})
    raw = [stats.ttest_rel(np.log(v), np.log(base)).pvalue for v in arms.values()]
    np.testing.assert_allclose(result.p_adjusted, multipletests(raw, method="holm")[1])
    assert set(result.method) == {"paired"} and result.high[1] < 0
    # one arm with other seeds: the arms are not all paired, so Dunnett for all
    arms_b = {"a": _arm(arms["a"], True), "b": _arm(arms["b"], True, seeds=list(range(6, 12)))}
    assert set(compare_arms(_arm(base, True), arms_b).method) == {"dunnett"}


def test_safex_compare_sets_arms_of_real_runs_against_a_baseline(safex):
    smoke = ["train", "--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "3"]
    smoke += ["--log-every", "20"]
    for seed in (0, 1, 2):
        assert safex(*smoke, "--seed", seed, "--out", f"base/seed-{seed}").code == 0
    for arm, gamma in (("low-gamma", "0.9"), ("lower-gamma", "0.8")):
        for seed in (0, 1):
            r = safex(*smoke, "--seed", seed, "--set", f"sac.gamma={gamma}", "--out",
                      f"{arm}/seed-{seed}")  # fmt: skip
            assert r.code == 0, r.err
    r = safex("compare", "base", "g0.9=low-gamma", "lower-gamma", "--out", "cmp")
    assert r.code == 0, r.err
    table = pd.read_csv("cmp/comparison.csv")
    assert list(table.arm) == ["g0.9", "lower-gamma"] and set(table.method) == {"dunnett"}
    assert (table.seeds == 2).all() and (table.baseline_seeds == 3).all()
    assert "Dunnett" in Path("cmp/comparison.md").read_text()
    # a training scalar of every arm in one figure
    r = safex("compare", "base", "g0.9=low-gamma", "--out", "fig", "--scalar", "losses/critic")
    assert r.code == 0, r.err
    assert Path("fig/comparison-losses-critic.png").read_bytes()[:4] == b"\x89PNG"
    assert "comparison-losses-critic.png" in Path("fig/comparison.md").read_text()
    # and a scalar's mean over each run's exploration phase (steps/s: the only one logged
    # before these short runs' warm-up ends), seed 1's by hand
    assert (
        safex("compare", "base", "g0.9=low-gamma", "--out", "sps", "--scalar", "charts/SPS").code
        == 0
    )
    log = pd.read_csv("low-gamma/seed-1/episodes.csv")
    scalars = pd.read_csv("low-gamma/seed-1/scalars.csv")
    switch = log[log.phase == "explore"].env_steps.iloc[-1]
    assert len(scalars) > len(scalars[scalars.step <= switch]) > 0
    by_hand = scalars[scalars.step <= switch]["charts/SPS"].mean()
    row = pd.read_csv("sps/comparison.csv").iloc[0]
    extremes = (row["charts/SPS explore_min"], row["charts/SPS explore_max"])
    assert any(v == pytest.approx(by_hand, rel=1e-9) for v in extremes), (by_hand, extremes)
    assert row["charts/SPS explore_min"] <= row["charts/SPS explore_mean"]
    assert "charts/SPS over the exploration phase" in Path("sps/comparison.md").read_text()
    one_sentence_error(
        safex("compare", "base", "low-gamma", "--scalar", "safety/rank_corr"), "safety/rank_corr"
    )
    one_sentence_error(safex("compare", "base", "nothing"), "nothing holds no finished run")
    one_sentence_error(safex("compare", "base", "base/seed-0"), "needs at least 2 seeds")


def test_a_nan_power_from_scipy_is_never_taken_for_enough():
    """2 seeds (one degree of freedom) and a large change: scipy's nct gives NaN in the far
    tail (nc = 12), which the power loop once read as 80% reached. The power is then a finite
    probability that agrees with a Monte Carlo of the t statistic, and 2 seeds are not enough."""
    from scipy import stats as st

    from safex_cli.report.stats import power, two_sided_t_power

    crit = float(st.t.ppf(0.975, 1))
    assert math.isnan(st.nct.cdf(-crit, 1, 12.0))  # the case, as scipy has it
    rng = np.random.default_rng(0)
    z, v = rng.standard_normal(200_000), rng.chisquare(1, 200_000)
    simulated = float((np.abs((z + 12.0) / np.sqrt(v)) > crit).mean())
    assert abs(two_sided_t_power(crit, 1, 12.0) - simulated) < 0.01
    assert 0.6 < simulated < 0.7
    # a paired cell of 2 seeds whose change has that noncentrality: below 80%, so 3 are needed
    effect = math.log1p(0.5)
    d = np.log(1.5) + np.array([-1, 1]) * effect / 12.0  # variance 2 (effect / 12)^2
    unit = [float(d.var(ddof=1))]
    assert abs(effect / math.sqrt(unit[0] / 2) - 12.0) < 1e-9
    assert 0.6 < power(unit, 2, effect) < 0.7
    plain = np.array([20.0, 20.0])
    assert seeds_needed([(plain, plain * np.exp(d))], 50.0, paired_design=True) == 3


def test_the_paper_is_credited_only_where_it_ran():
    """A task or method the paper did not run has no paper's change (its over-task mean is only
    for the paper's own tasks); the paper's tasks keep theirs."""
    from safex_cli.report.stats import paper_change

    assert paper_change("sac", "Pendulum-v1") is None
    assert paper_change("sac", "hopper[healthy_reward=0]") is None
    assert paper_change("rnd", "hopper") is None
    assert paper_change("sac", "hopper") == pytest.approx(100 * (386 / 241 - 1))
    assert paper_change("sac", "all") == pytest.approx(55.4, abs=0.05)
