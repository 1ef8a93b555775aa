import numpy as np
import pytest
from arl.shared.task import reward as R


def test_each_term_on_a_hand_made_case():
    cfg = R.PAPER
    assert R.r_dist(0.3, cfg.w_dist) == pytest.approx(-3.0)
    assert R.r_prog(0.30, 0.28, cfg.w_prog) == pytest.approx(0.6)
    assert R.r_goal(0.04, 0.05, cfg.w_goal) == 500.0
    assert R.r_goal(0.06, 0.05, cfg.w_goal) == 0.0
    assert R.r_time(cfg.w_time) == pytest.approx(-0.1)
    assert R.r_coll(True, cfg.w_coll) == -100.0
    assert R.r_coll(False, cfg.w_coll) == 0.0
    assert R.r_move(np.array([1.0, 0.0]), np.array([0.0, 0.0]), 0.05) == pytest.approx(-0.05)
    assert R.r_move(np.array([0.5, 0.5]), np.array([0.5, 0.5]), 0.05) == 0.0
    assert R.r_expl(4, 1.0) == pytest.approx(0.5)


def test_reward_terms_sum_to_eq8():
    terms = R.reward_terms(R.PAPER, d_prev=0.5, d_curr=0.45, delta_goal=0.05, collided=False,
                           action=np.array([1.0, 0.0]), prev_action=np.array([1.0, 0.0]), visits=1)
    assert set(terms) == {"r_dist", "r_prog", "r_goal", "r_time", "r_coll", "r_move", "r_expl"}
    assert R.total_reward(terms) == pytest.approx(-4.5 + 1.5 - 0.1)


def test_visit_counter_counts_cells():
    c = R.VisitCounter(0.1)
    assert c.visit(np.array([0.01, 0.02])) == 1
    assert c.visit(np.array([0.05, 0.09])) == 2
    assert c.visit(np.array([0.15, 0.02])) == 1
    c.reset()
    assert c.visit(np.array([0.01, 0.02])) == 1


def test_paper_preset_keeps_published_weights_and_toolkit_makes_crash_worse_than_wandering():
    p = R.reward_preset("paper")
    assert (p.w_dist, p.w_prog, p.w_goal, p.w_time, p.w_coll) == (10.0, 30.0, 500.0, 0.1, 100.0)
    wander = lambda c: 400 * (-c.w_dist * 0.5 - c.w_time)  # noqa: E731
    crash = lambda c: -c.w_coll  # noqa: E731
    assert crash(p) > wander(p)          # the paper's weakness
    t = R.reward_preset("toolkit")
    assert crash(t) < wander(t)          # the toolkit default fixes it
    with pytest.raises(Exception, match="unknown reward preset"):
        R.reward_preset("nope")
