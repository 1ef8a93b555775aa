"""How a tutorial runs: as a script, or cell by cell as a notebook.

Every numbered tutorial is a jupytext percent-format script: ``# %%`` starts a
code cell, ``# %% [markdown]`` a cell of prose. The same file runs

* as a script: ``python tutorials/01_env_and_state.py --quick --out DIR``;
* as a notebook: open it in Jupyter (with jupytext), VS Code or, converted by
  ``jupytext --to notebook``, in Colab. A notebook has no command line, so the
  flags come from the environment variable ``ARL_TUTORIAL_ARGS`` (for example
  ``ARL_TUTORIAL_ARGS="--quick"``), or from the ``argv`` list a cell sets.

Pictures and replays are saved under ``--out`` and their paths printed; in a
notebook :func:`show` also draws them under the cell. ``--out`` defaults to a
folder in the user's cache (``$XDG_CACHE_HOME/arl-toolkit/tutorials``, else
``~/.cache/arl-toolkit/tutorials``), never inside the repository, so that
running a tutorial leaves the working tree as it was.
"""

from __future__ import annotations

import argparse
import base64
import os
import shlex
import shutil
import sys
from pathlib import Path

#: the environment variable a notebook reads its flags from
ARGS_VARIABLE = "ARL_TUTORIAL_ARGS"
#: the repository the tutorials live in (exercise commands are written relative to it)
REPOSITORY = Path(__file__).resolve().parent.parent


def drop_unloadable_run(run: Path) -> None:
    """Delete the run folder ``run`` when this toolkit cannot load its checkpoint (a run saved by another
    version of it, its config naming a field that is gone), so that a tutorial re-run trains it again
    instead of failing on the folder it reuses."""
    saved = sorted((Path(run) / "checkpoints").glob("*.pt"))   # every one holds the run's config
    if not saved:
        return
    from arl.shared.errors import ToolkitError
    from arl.shared.runs.agents import load_agent

    try:
        load_agent(saved[-1])
    except ToolkitError as err:
        print(f"  {run} cannot be reused ({err}); training it again")
        shutil.rmtree(run)


def default_out() -> Path:
    """Where the tutorials write when no ``--out`` is given: the user's cache, outside the repository."""
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "arl-toolkit" / "tutorials"


def in_notebook() -> bool:
    """True inside a Jupyter kernel (IPython with a kernel attached), False in a plain script."""
    shell = sys.modules.get("IPython")
    if shell is None:
        return False
    ip = shell.get_ipython() if hasattr(shell, "get_ipython") else None
    return ip is not None and getattr(ip, "kernel", None) is not None


def parser(description: str) -> argparse.ArgumentParser:
    """The parser every tutorial starts from: ``--quick`` and ``--out``."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="the small version CI runs (seconds, not minutes)")
    p.add_argument("--out", default=None,
                   help=f"folder for pictures, replays and runs (default {default_out()})")
    return p


def arguments(p: argparse.ArgumentParser, argv: list[str] | None = None) -> argparse.Namespace:
    """Parse the tutorial's flags: ``argv`` if given, else the command line of a script, else (in a
    notebook) ``$ARL_TUTORIAL_ARGS``; the output folder is created."""
    if argv is None:
        argv = shlex.split(os.environ.get(ARGS_VARIABLE, "")) if in_notebook() else sys.argv[1:]
    args = p.parse_args(argv)
    args.out = Path(args.out) if args.out else default_out()
    args.out.mkdir(parents=True, exist_ok=True)
    return args


def show(path, caption: str | None = None, width: int | None = None) -> Path:
    """Print where a picture or replay was saved; in a notebook also draw it under the cell."""
    path = Path(path)
    print(f"  {caption + ': ' if caption else ''}{path}")
    if in_notebook():
        from IPython.display import HTML, Image, display

        if path.suffix.lower() == ".gif":  # an <img> with the data inline: every renderer shows a GIF so
            data = base64.b64encode(path.read_bytes()).decode("ascii")
            style = f' width="{width}"' if width else ""
            display(HTML(f'<img src="data:image/gif;base64,{data}" alt="{path.name}"{style}>'))
        else:
            display(Image(filename=str(path), width=width))
    return path


def shipped_curve(stage: str) -> Path:
    """The progress.csv of the shipped ``standard`` hybrid's training run, beside its checkpoint."""
    from arl.shared.experiments.shipped import CHECKPOINT_DIR

    return Path(CHECKPOINT_DIR) / f"standard_{stage}_ppo-smdp-mpc_s0.progress.csv"


def read_curve(path) -> dict:
    """The columns of a ``progress.csv`` (a file, or a run directory holding one) as float arrays, and
    ``"source"``: the file read. A missing file ends the tutorial with a one-line reason."""
    import csv

    import numpy as np

    path = Path(path)
    if path.is_dir():
        path = path / "progress.csv"
    if not path.is_file():
        raise SystemExit(f"no learning curve at {path}: pass a full run's progress.csv (or its run folder) "
                         "with --curve")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if len(rows) < 3:
        raise SystemExit(f"{path} has {len(rows)} row(s): too few updates to draw a learning curve")
    columns = {key: np.array([float(r[key]) if r[key] not in ("", None) else np.nan for r in rows])
               for key in rows[0]}
    columns["source"] = path
    return columns


def describe_curve(curve: dict, stage: str) -> str:
    """Where a learning curve came from, as a noun phrase: the shipped run's file, or which other file."""
    source = Path(curve["source"])
    size = f"{len(curve['timesteps'])} updates, {int(curve['timesteps'][-1]):,} steps"
    if source.resolve() == shipped_curve(stage).resolve():
        return f"the shipped standard run's {source.name} ({size})"
    return f"{source}, not the shipped run's curve ({size})"



def plot_curve(curve: dict, columns: list[str], path, title: str, labels: dict | None = None) -> Path:
    """One panel per column of a learning curve: the raw values per update (light), their exponential moving
    average (dark), dotted lines where the curriculum level rose. Returns the saved picture's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from arl.shared.viz.curves import smooth

    x = curve["timesteps"]
    fig, axes = plt.subplots(1, len(columns), figsize=(5.2 * len(columns), 3.8), squeeze=False)
    levels = curve.get("level")
    rises = [] if levels is None else [(x[i], int(levels[i])) for i in range(1, len(x)) if levels[i] > levels[i - 1]]
    for ax, column in zip(axes[0], columns):
        y = curve[column]
        keep = ~np.isnan(y)
        ax.plot(x[keep], y[keep], "o", color="tab:blue", alpha=0.3, ms=3, label="per update")
        if keep.sum() >= 6:
            ax.plot(x[keep], smooth(y[keep]), color="tab:blue", lw=2, label="smoothed")
        for t, level in rises:
            ax.axvline(t, color="gray", ls=":", lw=1)
            ax.annotate(f"level {level}", (t, 0.02), xycoords=("data", "axes fraction"), fontsize=7,
                        xytext=(3, 0), textcoords="offset points")
        ax.set_xlabel("timesteps")
        ax.set_title((labels or {}).get(column, column.replace("_", " ")), fontsize=10)
        ax.grid(alpha=0.3)
        if column.endswith("success_rate"):
            ax.set_ylim(-0.03, 1.03)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


class SpawnedWorkersSkipThisFile:
    """``with SpawnedWorkersSkipThisFile(): run_comparison(...)``: worker processes start without
    running this tutorial again.

    A process started with multiprocessing's "spawn" method imports the parent's main script
    first; a tutorial is a script whose cells run at import, so every worker would run the whole
    tutorial again. Within this block the main module has no file to import (as in a notebook,
    whose workers never import it); the jobs' code lives in ``arl`` and imports from there.
    """

    def __enter__(self):
        main = sys.modules["__main__"]
        self._main, self._file = main, main.__dict__.pop("__file__", None)
        self._spec = getattr(main, "__spec__", None)
        main.__spec__ = None
        return self

    def __exit__(self, *exc):
        if self._file is not None:
            self._main.__file__ = self._file
        self._main.__spec__ = self._spec
        return False
