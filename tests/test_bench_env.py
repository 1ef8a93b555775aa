"""Tests of benchmarks/bench_env.py: one run prints both stages' figures against the bars, and a profile."""

from arl.bench import bench_env


def test_one_run_gives_both_stages_figures_and_bar_verdicts(capsys):
    out = bench_env.main(["--steps", "30", "--repeats", "1"])
    assert set(out) == {"2d", "3d"}
    for stage, figures in out.items():
        assert figures["env_cpu_steps_per_s"] > 0 and figures["env_steps_per_s"] > 0
        assert (figures["bar"], figures["aim"]) == bench_env.BARS[stage]
        assert figures["passes_bar"] == (figures["env_cpu_steps_per_s"] >= figures["bar"])
        assert figures["raw_sim_us_per_step"] > 0
    printed = capsys.readouterr().out
    assert "stage 2d:" in printed and "stage 3d:" in printed and printed.count("bar >=") == 2


def test_profile_lists_the_env_step_among_its_top_entries(capsys):
    out = bench_env.main(["--stage", "2d", "--steps", "50", "--repeats", "1", "--profile", "--top", "40"])
    assert "ncalls" in out["profile"] and "(step)" in out["profile"]
    assert len(out["profile"].splitlines()) <= 41
    assert "profile of 50 steps" in capsys.readouterr().out
