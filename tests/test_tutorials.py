"""The tutorials teach what the code does: every numbered tutorial is a jupytext percent-format script that runs
in --quick mode, ends in a picture and a GIF replay and in its "what you should see" and exercises blocks; its
exercise commands parse (and their --set keys exist) and write only under the tutorial's --out; it cites no
file outside the repository and no module path that is not there; the paper-to-code map of tutorials/README.md
names functions that import and tests that exist. tests/test_tutorial_notebooks.py runs them as notebooks."""

from __future__ import annotations

import importlib
import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TUTORIAL_DIR = ROOT / "tutorials"
#: every numbered tutorial, found by name: a new tutorial NN_name.py joins every test here by being there
TUTORIALS = sorted(TUTORIAL_DIR.glob("[0-9][0-9]_*.py"))
README = TUTORIAL_DIR / "README.md"


def _markers():
    spec = importlib.util.spec_from_file_location("expected_output", TUTORIAL_DIR / "expected_output.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, module)  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


MARK = _markers()


def check_command(command: str) -> None:
    """An exercise's command must run as written: `arl ...` parses (and its --set keys exist), a tutorial's
    flags exist in that tutorial."""
    assert "&&" not in command and ";" not in command, f"one command per exercise: {command}"
    words = shlex.split(command)
    if words[:3] == ["arl", "bench", "slack"]:   # a benchmark's own flags, parsed by its own parser
        from arl.bench.bench_slack import build_parser as slack_parser

        slack_parser().parse_args(words[3:])  # SystemExit (a failed test) on an unknown flag or value
        return
    if words[0] == "arl":
        from arl.shared.cli import _train_config, build_parser

        args = build_parser().parse_args(words[1:])  # SystemExit (a failed test) on an unknown flag
        if args.command == "train":
            args.stage = args.stage or "2d"  # as cmd_train does
            _train_config(args)  # applies --set: an unknown key is a ToolkitError
        elif args.command == "compare":
            from arl.shared.experiments.compare import LEARNED, config_from_args, train_config

            config = config_from_args(args)
            for algo in (m for m in config.rows() if m in LEARNED):
                train_config(config, algo, config.seeds[0])
        return
    if words[:3] == ["python", "-m", "arl.bench.bench_recovery"]:
        from arl.bench.bench_recovery import main

        parser_flags = {"--checkpoint", "--suite", "--sides", "--windows", "--while-moving", "--json"}
        assert {w for w in words[3:] if w.startswith("--")} <= parser_flags, command
        assert callable(main)
        return
    if words[:3] == ["python", "-m", "arl.bench.bench_options"]:   # a benchmark a tutorial points at
        from arl.bench.bench_options import main

        parser_flags = {"--stage", "--suite", "--kinds", "--json"}
        assert {w for w in words[3:] if w.startswith("--")} <= parser_flags, command
        assert callable(main)
        return
    assert words[0] == "python" and words[1].startswith("tutorials/"), f"not an arl or tutorial command: {command}"
    script = ROOT / words[1]
    assert script.exists(), f"{command}: no {words[1]}"
    source = script.read_text()
    common = ("--quick", "--out")   # every tutorial's, from tutorial_setup.parser
    for flag in (w for w in words[2:] if w.startswith("--")):
        assert flag in common or f'"{flag}"' in source, f"{command}: {script.name} has no flag {flag}"


def blocks(stdout: str) -> tuple[list[str], list[dict[str, str]]]:
    """The bullets of the "what you should see" block and the exercises (change, predict, run, compare)."""
    see = stdout.split(MARK.WHAT_YOU_SHOULD_SEE, 1)[1].split(MARK.EXERCISES, 1)[0]
    bullets = [line for line in see.splitlines() if line.startswith("  * ")]
    exercises: list[dict[str, str]] = []
    for line in stdout.split(MARK.EXERCISES, 1)[1].splitlines():
        head = re.match(r"  \d+\. Change: (.*)", line)
        if head:
            exercises.append({"change": head.group(1)})
        for key in ("Predict", "Run", "Compare"):
            if line.startswith(f"     {key}: ") and exercises:
                exercises[-1][key.lower()] = line.split(": ", 1)[1]
    return bullets, exercises


@pytest.mark.slow
@pytest.mark.parametrize("script", TUTORIALS, ids=[t.stem for t in TUTORIALS])
def test_tutorial_runs_in_quick_mode_and_ends_with_what_you_should_see_and_exercises(script, tmp_path):
    proc = subprocess.run([sys.executable, str(script), "--quick", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert list(tmp_path.glob("*.png")), "a tutorial ends in a picture"
    assert MARK.WHAT_YOU_SHOULD_SEE in proc.stdout and MARK.EXERCISES in proc.stdout
    assert MARK.FAILED not in proc.stdout, proc.stdout.split(MARK.WHAT_YOU_SHOULD_SEE, 1)[1]
    bullets, exercises = blocks(proc.stdout)
    assert len(bullets) >= 3, "expected numbers, with their spread and meaning"
    assert any(MARK.CHECKED in b for b in bullets), "at least one claim the tutorial checked itself"
    assert 2 <= len(exercises) <= 3, exercises
    for exercise in exercises:
        assert set(exercise) == {"change", "predict", "run", "compare"}, exercise
        check_command(exercise["run"])
        assert_writes_under(exercise["run"], tmp_path)
    gifs = list(tmp_path.glob("*.gif"))
    assert gifs, "a tutorial that runs an episode saves its replay"
    for gif in gifs:
        assert gif.name in proc.stdout or str(gif) in proc.stdout, f"{gif.name} is saved but its path not printed"


def assert_writes_under(command: str, out: Path) -> None:
    """Every folder an exercise's command writes (--out, --record) is under the tutorial's --out."""
    words = shlex.split(command)
    for flag, value in zip(words, words[1:]):
        if flag in ("--out", "--record"):
            assert Path(value).resolve().is_relative_to(out.resolve()), f"{command}: writes {value} outside {out}"


def test_an_exercise_writing_into_the_repository_is_refused(tmp_path):
    assert_writes_under(f"arl train --out {tmp_path / 'ex'}", tmp_path)
    with pytest.raises(AssertionError):
        assert_writes_under("arl train --out runs/ex02", tmp_path)


@pytest.mark.parametrize("script", TUTORIALS, ids=[t.stem for t in TUTORIALS])
def test_tutorial_is_a_percent_format_script_with_prose_cells(script):
    import jupytext

    text = script.read_text()
    assert "def main(" not in text and "__main__" not in text, "cells at the top level, as a notebook runs them"
    notebook = jupytext.read(script)
    kinds = [cell.cell_type for cell in notebook.cells]
    assert kinds.count("markdown") >= 3 and kinds.count("code") >= 3, kinds
    assert notebook.cells[0].cell_type == "markdown" and notebook.cells[0].source.startswith(f"# Tutorial {script.name[:2]}")


def test_tutorials_write_outside_the_repository_by_default():
    sys.path.insert(0, str(TUTORIAL_DIR))
    from tutorial_setup import default_out

    assert not default_out().resolve().is_relative_to(ROOT)
    for script in TUTORIALS:
        assert '"outputs/' not in script.read_text() and "runs/ex" not in script.read_text(), script.name


def test_every_exercise_command_form_is_checked():
    """The checker refuses what a student could not run: unknown flags and --set keys, missing tutorials."""
    check_command("arl train --algo ppo --timesteps 100 --set ppo.learning_rate=1e-3 env.difficulty=1")
    check_command("python tutorials/01_env_and_state.py --seed 5")
    for bad in ("arl train --set ppo.no_such_key=1", "arl evaluate --no-such-flag",
                "python tutorials/01_env_and_state.py --no-such-flag", "python tutorials/99_missing.py"):
        with pytest.raises((Exception, SystemExit)):
            check_command(bad)


CITED_PATH = re.compile(r"(?<![\w./])((?:shared|tests|benchmarks|stage1_2d|stage2_3d|tutorials|docs)/[\w./-]*\w)")
CITED_MODULE = re.compile(r"(?<![\w./])(shared(?:\.[A-Za-z_]\w*)+)")


def _resolves(dotted: str) -> bool:
    """``arl.shared.a.b.name``: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


@pytest.mark.parametrize("path", [*TUTORIALS, README], ids=[p.name for p in [*TUTORIALS, README]])
def test_tutorials_cite_only_files_and_modules_in_the_repository(path):
    text = path.read_text()
    outside = [bad for bad in ("../shared", "ANCHORS.md", "/work/") if bad in text]
    missing = [p for p in CITED_PATH.findall(text) if not (ROOT / p).exists() and "*" not in p]
    unknown = sorted({m for m in CITED_MODULE.findall(text) if not _resolves(m)})
    assert not outside, f"{path.name} cites files outside the repository: {outside}"
    assert not missing, f"{path.name} cites paths that do not exist: {missing}"
    assert not unknown, f"{path.name} cites module paths that do not resolve: {unknown}"


def map_rows() -> list[tuple[str, str, str, str]]:
    """``(paper, file:function, test, tutorials)`` of the README's paper-to-code map."""
    section = README.read_text().split("## Paper-to-code map", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[1].startswith("`") and ":" in cells[1]:
            rows.append((cells[0], cells[1].strip("`"), cells[2].strip("`"), cells[3]))
    return rows


def test_paper_to_code_map_names_functions_that_exist():
    rows = map_rows()
    assert len(rows) >= 20
    numbers = {t.name[:2] for t in TUTORIALS}
    for paper, target, test, tutorials in rows:
        file, name = target.split(":")
        assert (ROOT / file).exists(), f"{paper}: no file {file}"
        module = file.removesuffix(".py").replace("/", ".")
        if module.startswith("tutorials."):   # tutorials/ is not a package: its modules import by name
            sys.path.insert(0, str(TUTORIAL_DIR))
            module = module.split(".", 1)[1]
        obj = importlib.import_module(module)
        for attr in name.split("."):
            assert hasattr(obj, attr), f"{paper}: {file} has no {name}"
            obj = getattr(obj, attr)
        assert callable(obj), f"{paper}: {target} is not a function or class"
        test_file, _, test_name = test.partition("::")
        assert (ROOT / test_file).exists(), f"{paper}: no test file {test_file}"
        if test_name:
            assert re.search(rf"^def {re.escape(test_name)}\(", (ROOT / test_file).read_text(), re.M), \
                f"{paper}: {test_file} has no {test_name}"
        for number in re.findall(r"\b(\d\d)\b(?! \(planned\))", tutorials):
            assert number in numbers, f"{paper}: no tutorial {number}"


def test_tutorials_are_listed_in_their_readme():
    readme = README.read_text()
    for script in TUTORIALS:
        assert script.name in readme
