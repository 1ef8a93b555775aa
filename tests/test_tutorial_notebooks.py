"""Every tutorial runs as a notebook too: jupytext reads the percent-format script, nbclient executes it
cell by cell in a Jupyter kernel in quick mode, and the executed notebook holds its pictures and its
"What you should see" block with no claim that failed."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tutorials"))

import expected_output as MARK  # noqa: E402
from notebooks import TUTORIALS, execute  # noqa: E402


def _text(notebook) -> str:
    return "".join(o.get("text", "") for c in notebook.cells if c.cell_type == "code" for o in c.outputs
                   if o.get("output_type") == "stream")


def _pictures(notebook) -> int:
    count = 0
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            data = output.get("data", {})
            count += "image/png" in data or "<img" in data.get("text/html", "")
    return count


@pytest.mark.slow
@pytest.mark.parametrize("script", TUTORIALS, ids=[t.stem for t in TUTORIALS])
def test_tutorial_runs_as_a_notebook_in_quick_mode(script, tmp_path):
    notebook = execute(script, tmp_path, quick=True)
    errors = [o for c in notebook.cells if c.cell_type == "code" for o in c.outputs if o.get("output_type") == "error"]
    assert not errors, errors
    text = _text(notebook)
    assert MARK.WHAT_YOU_SHOULD_SEE in text and MARK.EXERCISES in text
    assert MARK.FAILED not in text
    assert _pictures(notebook) >= 1, "a notebook shows its pictures under the cells that made them"
    markdown = [c for c in notebook.cells if c.cell_type == "markdown"]
    assert len(markdown) >= 3 and markdown[0].source.startswith("# Tutorial"), "prose cells, a title first"
