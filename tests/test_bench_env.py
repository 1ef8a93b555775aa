"""Tests of benchmarks/bench_env.py: one run prints both stages' figures against the bars, and a profile."""

import json

import pytest
from arl.bench import bench_env


def test_one_run_gives_both_stages_figures_and_bar_verdicts(capsys):
    out = bench_env.main(["--steps", "30", "--repeats", "1"])
    assert set(out) == {"2d", "3d"}
    for stage, figures in out.items():
        assert figures["env_cpu_steps_per_s"] > 0 and figures["env_steps_per_s"] > 0
        # rates and times per step are the same measurement in two units
        assert figures["env_cpu_steps_per_s"] == pytest.approx(1e6 / figures["env_cpu_us_per_step"])
        assert figures["raw_sim_steps_per_s"] == pytest.approx(1e6 / figures["raw_sim_us_per_step"])
        # the simulator's own calls are part of a step, and the rest is the toolkit's
        assert 0 < figures["raw_sim_us_per_step"] < figures["env_cpu_us_per_step"] * 1.5
        assert figures["overhead_us_per_step"] == pytest.approx(
            figures["env_cpu_us_per_step"] - figures["raw_sim_us_per_step"])
        assert (figures["bar"], figures["aim"]) == bench_env.BARS[stage]
        assert figures["passes_bar"] == (figures["env_cpu_steps_per_s"] >= figures["bar"])
    printed = capsys.readouterr().out
    assert "stage 2d:" in printed and "stage 3d:" in printed and printed.count("bar >=") == 2


def test_profile_lists_the_env_step_among_its_top_entries(capsys):
    out = bench_env.main(["--stage", "2d", "--steps", "50", "--repeats", "1", "--profile", "--top", "40"])
    assert "ncalls" in out["profile"] and "(step)" in out["profile"]
    assert len(out["profile"].splitlines()) <= 41
    assert "profile of 50 steps" in capsys.readouterr().out


def test_json_holds_the_figures_and_what_made_them(tmp_path, capsys):
    from arl.shared.runs.provenance import code_fingerprint, machine_fingerprint

    path = tmp_path / "bench_env.json"
    out = bench_env.main(["--stage", "2d", "--steps", "20", "--repeats", "1", "--json", str(path)])
    data = json.loads(path.read_text())
    assert data["benchmark"] == "env" and data["command"] == f"arl bench env --stage 2d --steps 20 --repeats 1 --json {path}"
    assert data["figures"] == {"2d": json.loads(json.dumps(out))}  # keyed by stage, one or both
    assert data["machine"] == machine_fingerprint() and data["code"] == code_fingerprint()
