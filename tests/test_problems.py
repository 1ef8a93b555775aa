"""The problem set: every problem of tutorials/problems/README.md has a solution, kept apart in
tutorials/solutions/, and every solution's hand computation agrees with the toolkit."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "tutorials" / "problems" / "README.md"
SOLUTIONS = sorted((ROOT / "tutorials" / "solutions").glob("p[0-9]*_*.py"))


def load(path: Path):
    spec = importlib.util.spec_from_file_location(f"solution_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_every_problem_has_one_solution_and_a_grade():
    headings = re.findall(r"^## P(\d+) \(([123])\) ", PROBLEMS.read_text(), re.M)
    numbers = [int(n) for n, _ in headings]
    assert 6 <= len(numbers) <= 10 and numbers == list(range(1, len(numbers) + 1)), headings
    assert [int(re.match(r"p(\d+)_", s.name).group(1)) for s in SOLUTIONS] == numbers
    assert {grade for _, grade in headings} == {"1", "2", "3"}, "the set spans the three grades"


@pytest.mark.parametrize("path", SOLUTIONS, ids=[s.stem for s in SOLUTIONS])
def test_solution_agrees_with_the_toolkit(path):
    module = load(path)
    answer = module.check()   # AssertionError when the hand computation and the toolkit disagree
    assert answer == module.answer()


def test_a_wrong_answer_fails_its_check(monkeypatch):
    module = load(next(s for s in SOLUTIONS if s.name.startswith("p1_")))
    monkeypatch.setattr(module, "answer", lambda: {"R": 0.0, "next_value_discount": 1.0})
    with pytest.raises(AssertionError):
        module.check()
