from arl.shared.task.curriculum import Curriculum, CurriculumConfig


def _successes_until_promotion(cur, limit=100):
    for n in range(1, limit + 1):
        if cur.record(True):
            return n
    return None


def test_promotion_on_a_scripted_success_stream():
    cur = Curriculum(CurriculumConfig(levels=(0, 1, 2, 3), promote_at=0.6, window=10, min_episodes=10))
    assert cur.difficulty == 0
    # 10 failures: no promotion however long we wait at a low success rate
    assert not any(cur.record(False) for _ in range(30))
    assert cur.difficulty == 0
    # now succeed: the rolling rate over the last 10 reaches 0.6 at the 6th success
    assert _successes_until_promotion(cur) == 6 and cur.difficulty == 1
    # a fresh level needs a full window (and min_episodes) before the next promotion, even at 100%
    assert _successes_until_promotion(cur) == 10 and cur.difficulty == 2
    assert _successes_until_promotion(cur) == 10
    assert cur.difficulty == 3 and cur.at_last_level
    assert not any(cur.record(True) for _ in range(20))   # no level beyond the last
    assert cur.difficulty == 3


def test_mixed_stream_below_threshold_does_not_promote():
    cur = Curriculum(CurriculumConfig(promote_at=0.6, window=10, min_episodes=5))
    stream = [True, False] * 20                      # 50% success
    assert not any(cur.record(s) for s in stream)
    assert cur.difficulty == 0


def test_disabled_curriculum_trains_at_the_env_difficulty():
    from dataclasses import replace

    from arl.shared.runs.config import make_preset, training_levels
    from arl.shared.runs.hooks import validation_suite

    cfg = make_preset("quick", "ppo")
    assert training_levels(cfg) == (0, 1)
    off = replace(cfg, curriculum=CurriculumConfig(enabled=False), env=replace(cfg.env, difficulty=2))
    assert training_levels(off) == (2,)
    assert {s.group for s in validation_suite(off)} == {"crossing"}
    assert {s.group for s in validation_suite(cfg)} == {"open", "blocker"}


def test_state_round_trip_resumes_mid_level():
    cfg = CurriculumConfig(window=10, min_episodes=10, promote_at=0.6)
    a = Curriculum(cfg)
    for s in [True] * 12 + [False, True, True]:
        a.record(s)
    b = Curriculum(cfg)
    b.load_state_dict(a.state_dict())
    assert (b.difficulty, b.episodes_at_level, list(b.recent)) == (a.difficulty, a.episodes_at_level, list(a.recent))
    stream = [True] * 12
    assert [a.record(s) for s in stream] == [b.record(s) for s in stream]
