"""Tests of shared/experiments/report.py: the bootstrap, the IQM, the verdict, the budget arithmetic."""

import numpy as np
import pytest
from arl.shared.experiments.report import (
    BETTER,
    TIED,
    WORSE,
    compare_intervals,
    interquartile_mean,
    interval_estimates,
    resample_indices,
    stratified_bootstrap,
    training_wall_clock,
    verdict,
)
from scipy.stats import trim_mean


def test_bootstrap_interval_over_scenarios_matches_a_hand_computation():
    # one run (a deterministic baseline), scenarios scoring 0, 0, 1. A replicate draws 3 scenarios
    # with replacement: mean k/3 with k ~ Binomial(3, 1/3), P(k) = 8/27, 12/27, 6/27, 1/27, so the
    # CDF is 0.296, 0.741, 0.963, 1: the 25th percentile is 0 and the 75th is 2/3; the 2.5th is 0
    # and the 97.5th is 1 (the top 1/27 = 3.7 % is more than the 2.5 % tail).
    x = {"success_rate": np.array([[0.0, 0.0, 1.0]])}
    half = stratified_bootstrap(x, reps=40_000, confidence=0.5, seed=1)["success_rate"]
    assert half["mean"] == pytest.approx(1 / 3)
    assert half["mean_ci"] == pytest.approx([0.0, 2 / 3])
    full = stratified_bootstrap(x, reps=40_000, confidence=0.95, seed=1)["success_rate"]
    assert full["mean_ci"] == pytest.approx([0.0, 1.0])


def test_bootstrap_resamples_runs_within_each_scenario_as_a_hand_computation_says():
    # two runs that disagree on both scenarios: [[0, 0], [1, 1]]. Scenario draws do not matter (the
    # columns are equal); each of the 4 cells picks its run independently, so the replicate mean is
    # k/4 with k ~ Binomial(4, 1/2): P = 1, 4, 6, 4, 1 (/16); CDF 0.0625, 0.3125, 0.6875, 0.9375, 1.
    x = np.array([[0.0, 0.0], [1.0, 1.0]])
    rows, cols = resample_indices(2, 2, 80_000, np.random.default_rng(0))
    means = x[rows, cols].mean(axis=(1, 2))
    freq = [np.mean(np.isclose(means, k / 4)) for k in range(5)]
    assert freq == pytest.approx([1 / 16, 4 / 16, 6 / 16, 4 / 16, 1 / 16], abs=0.006)
    est = stratified_bootstrap({"r": x}, reps=40_000, confidence=0.5, seed=2)["r"]
    assert est["mean"] == 0.5 and est["mean_ci"] == pytest.approx([0.25, 0.75])
    # runs are never mixed across scenarios: [[0, 1], [0, 1]] has identical runs, so only the
    # scenario draw varies: mean 0, 1/2, 1 with P 1/4, 1/2, 1/4 (CDF 0.25, 0.75, 1), so the 30th
    # and 70th percentiles (a 40 % interval) are both 1/2 (mixing runs across scenarios would not
    # give that: it would be the Binomial(4, 1/2) case above)
    est = stratified_bootstrap({"r": x.T.copy()}, reps=40_000, confidence=0.4, seed=2)["r"]
    assert est["mean_ci"] == pytest.approx([0.5, 0.5])


def test_interquartile_mean_is_scipys_trim_mean_and_skips_nans():
    values = np.array([1.0, 2, 3, 4, 5, 6, 7, 100])
    assert interquartile_mean(values) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 5, 8, 13, 40):
        x = rng.normal(size=(6, n))
        assert interquartile_mean(x, axis=1) == pytest.approx(trim_mean(x, 0.25, axis=1))
    with_nan = np.array([np.nan, 1.0, 2, 3, 4, np.nan])
    assert interquartile_mean(with_nan) == pytest.approx(trim_mean([1.0, 2, 3, 4], 0.25))
    assert np.isnan(interquartile_mean(np.array([np.nan, np.nan])))


def test_a_deterministic_baseline_still_gets_an_interval_over_scenarios():
    episodes = [{"scenario": f"open-{i:02d}", "group": "open", "success": i % 2 == 0, "return": float(i),
                 "steps": 10 + i, "final_goal_distance": 0.1, "collided": False, "min_clearance": None,
                 "decisions": 10 + i} for i in range(8)]
    est = interval_estimates([{"episodes": episodes}], "greedy", reps=2_000)
    lo, hi = est["overall"]["success_rate"]["mean_ci"]
    assert lo < 0.5 < hi
    assert est["overall"]["mean_min_clearance"]["mean"] is None  # no obstacles: no clearance, no interval
    assert est["kinds"]["open"]["mean"] == 0.5


def test_the_bootstrap_is_reproducible_and_seeded_per_method():
    episodes = [{"scenario": f"s-{i:02d}", "group": "s", "success": i < 3, "return": float(i), "steps": i,
                 "final_goal_distance": 0.1, "collided": False, "min_clearance": 0.2, "decisions": i}
                for i in range(6)]
    records = [{"episodes": episodes}, {"episodes": episodes}]
    assert interval_estimates(records, "ppo", reps=500) == interval_estimates(records, "ppo", reps=500)


def test_compare_intervals():
    assert compare_intervals([0.6, 0.8], [0.2, 0.5]) == BETTER
    assert compare_intervals([0.2, 0.5], [0.6, 0.8]) == WORSE
    assert compare_intervals([0.2, 0.65], [0.6, 0.8]) == TIED
    assert compare_intervals(None, [0.6, 0.8]) == TIED


def _method(mean, ci, kind="learned", label=None):
    return {"label": label, "kind": kind, "estimates": {"success_rate": {"mean": mean, "mean_ci": ci}}}


def test_verdict_says_not_distinguishable_for_overlapping_intervals_and_better_for_separated_ones():
    methods = {"ppo": _method(0.30, [0.10, 0.50], label="PPO"),
               "ppo-smdp": _method(0.45, [0.25, 0.65], label="PPO+SMDP"),
               "ppo-smdp-mpc": _method(0.80, [0.70, 0.90], label="PPO+SMDP+MPC"),
               "mpc": _method(0.85, [0.75, 0.95], "baseline", "MPC alone"),
               "random": _method(0.0, [0.0, 0.0], "baseline", "random")}
    v = verdict(methods)
    assert v["pairs"]["ppo-smdp"]["ppo"] == TIED  # 0.45 > 0.30 in the means, but the intervals overlap
    assert v["pairs"]["ppo-smdp-mpc"]["ppo-smdp"] == BETTER
    assert v["pairs"]["mpc"]["ppo-smdp-mpc"] == TIED
    assert v["best"] == ["mpc", "ppo-smdp-mpc"]
    assert "no method won outright" in v["text"]
    assert "not distinguishable from MPC alone" in v["text"]
    assert "better than PPO, PPO+SMDP, random" in v["text"]
    assert v["paper_order"] == "holds in the means only" and not v["paper_order_reproduced"]
    assert "PPO+SMDP vs PPO: not distinguishable" in v["text"]

    methods["mpc"] = _method(0.99, [0.95, 1.0], "baseline", "MPC alone")
    methods["ppo-smdp"] = _method(0.55, [0.51, 0.65], label="PPO+SMDP")
    v = verdict(methods)
    assert v["best"] == ["mpc"] and "MPC alone is better than every other method" in v["text"]
    assert "a baseline that learns nothing (MPC alone) beat the paper's full system" in v["text"]
    assert v["paper_order"] == "holds" and v["paper_order_reproduced"]


def test_training_wall_clock_sums_the_segments_of_a_resumed_run():
    # time_s restarts from 0 where the run was resumed (after the 3 s row)
    assert training_wall_clock(np.array([1.0, 3.0, 0.5, 2.0])) == pytest.approx(5.0)
    assert training_wall_clock(np.array([np.nan])) is None
