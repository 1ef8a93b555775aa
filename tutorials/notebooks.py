"""Run the tutorials as notebooks: ``python tutorials/notebooks.py --quick --into DIR [NN ...]``.

Each percent-format tutorial is read by jupytext, executed cell by cell in a Jupyter kernel
by nbclient (its flags in ``ARL_TUTORIAL_ARGS``, its pictures and runs under ``--out``) and
written to ``DIR/NN_name.ipynb`` with every output. ``make docs`` renders those notebooks
on the site; ``tests/test_tutorial_notebooks.py`` executes them the same way.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TUTORIALS = sorted(HERE.glob("[0-9][0-9]_*.py"))


def execute(script: Path, out: Path, quick: bool = True, timeout: int = 900, extra_args: str = ""):
    """The executed notebook of ``script`` (nbformat NotebookNode); raises nbclient's CellExecutionError
    when a cell fails (a "What you should see" claim that no longer holds included)."""
    import jupytext
    import nbclient

    notebook = jupytext.read(script)
    notebook.metadata["kernelspec"] = {"display_name": "Python 3", "language": "python", "name": "python3"}
    flags = " ".join(part for part in ("--quick" if quick else "", f"--out {out}", extra_args) if part)
    previous = os.environ.get("ARL_TUTORIAL_ARGS")
    os.environ["ARL_TUTORIAL_ARGS"] = flags   # the kernel inherits the environment
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        client = nbclient.NotebookClient(notebook, timeout=timeout, kernel_name="python3",
                                         resources={"metadata": {"path": str(HERE)}})
        client.execute()
    finally:
        if previous is None:
            os.environ.pop("ARL_TUTORIAL_ARGS", None)
        else:
            os.environ["ARL_TUTORIAL_ARGS"] = previous
    return notebook


def main(argv=None) -> int:
    import nbformat

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("numbers", nargs="*", help="tutorial numbers to run (default: all)")
    parser.add_argument("--into", required=True, help="folder for the executed .ipynb files")
    parser.add_argument("--out", help="the tutorials' --out (default: INTO/outputs)")
    parser.add_argument("--quick", action="store_true", help="run each tutorial with --quick")
    args = parser.parse_args(argv)
    into = Path(args.into)
    into.mkdir(parents=True, exist_ok=True)
    chosen = [t for t in TUTORIALS if not args.numbers or t.name[:2] in args.numbers]
    for script in chosen:
        out = Path(args.out) if args.out else into / "outputs" / script.stem
        out.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        notebook = execute(script, out, quick=args.quick)
        nbformat.write(notebook, into / f"{script.stem}.ipynb")
        print(f"{script.name}: executed in {time.perf_counter() - start:.0f} s -> {into / (script.stem + '.ipynb')}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
