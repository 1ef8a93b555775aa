"""The documents' figures, filled from the results files that hold them: ``--write`` fills, ``--check`` compares.

Every measured figure in ``README.md`` (and in ``checkpoints/README.md``) sits
in a results block, between two markers that name the view and the files the
figures come from::

    <!-- results: table docs/results/compare_standard_2d.md | success rate (%); collision rate (%); wall -->
    | method | success rate (%) | collision rate (%) | wall (10) |
    ...
    <!-- /results -->

``python -m arl.shared.experiments.readme --write`` renders every block from
its files; ``--check`` renders them and reports each block whose text differs
from its files, and each measured figure (a percentage, a ratio ``2.1x``, a
time in ms or us) written outside a block, so a document cannot drift from
the results behind it. The results files are remade by their commands
(``make results``: ``arl compare ... --out``, ``arl bench ... --json``,
``python -m arl.shared.experiments.shipped --record``), then ``--write``.

Views (``VIEW FILE [FILE ...] [| OPTION [| OPTION]]``):

* ``table FILE.md | COLUMN; COLUMN [| rows: LABEL; LABEL]``: columns of a
  comparison's ``table.md`` (its method tables: the first table holding a
  column wins; a column is named by its header or the start of it, ``wall``
  for ``wall (10)``), one row per method in the file's order, or the rows named;
* ``verdict FILE.md``: the verdict paragraph of a comparison's ``table.md``;
* ``speed FILE.json ...``: the speed table, one row per benchmark file written
  by ``arl bench NAME --json`` (:data:`SPEED_ROWS` says how each reads), with
  the machine it was measured on;
* ``record FILE.json``: a shipped checkpoint's record (``checkpoints/NAME.json``):
  its whole-suite figures per kind and the machine that made them.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any, Callable

from arl.shared.errors import ToolkitError
from arl.shared.runs.provenance import describe_machine

#: the documents with results blocks, relative to the repository's top, and whether every measured
#: figure in them must sit in a block (checkpoints/README.md also tells how the recipes were found,
#: with the tuning measurements of the time, which have no results file)
DOCUMENTS = {"README.md": True, "checkpoints/README.md": False}
BLOCK = re.compile(r"<!-- results: (?P<spec>.*?) -->\n(?P<body>.*?)<!-- /results -->", re.S)
#: what counts as a measured figure outside a block: a percentage, a ratio, a time per step or call
FIGURE = re.compile(r"(?<![\w.])\d[\d,]*(?:\.\d+)?(?:\s?%|x\b|\s?(?:ms|us)\b)")
#: figures that are settings, not measurements (the confidence of every interval)
SETTINGS = ("95 %",)


def repository_root() -> Path:
    """The checkout the toolkit runs from (its ``README.md`` beside ``shared/``)."""
    import arl.shared

    root = Path(next(iter(arl.shared.__path__))).resolve().parent
    if not (root / "README.md").is_file():
        raise ToolkitError(f"{root}: no README.md here; the documents are checked in a checkout of the toolkit")
    return root


# -- reading the results files -----------------------------------------------------------------------
def _read_text(path: Path) -> str:
    try:
        return path.read_text()
    except OSError as err:
        raise ToolkitError(f"{path}: cannot read the results file ({err.strerror or err})") from None


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(_read_text(path))
    except json.JSONDecodeError as err:
        raise ToolkitError(f"{path}: not JSON ({err})") from None


def markdown_tables(text: str) -> list[list[list[str]]]:
    """Every table of a markdown text: a list of rows (the header first), each a list of cells."""
    tables, current = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= set("-:") for c in cells):  # not the |---| rule
                current.append(cells)
        elif current:
            tables.append(current)
            current = []
    return tables


def method_rows(path: Path) -> tuple[list[str], dict[str, dict[str, str]]]:
    """The methods of a comparison table (in order) and, per method, every column of its method tables."""
    order: list[str] = []
    cells: dict[str, dict[str, str]] = {}
    for table in markdown_tables(_read_text(path)):
        head = table[0]
        if head[0] != "method":
            continue
        for row in table[1:]:
            label = row[0]
            if label not in cells:
                order.append(label)
                cells[label] = {}
            for name, value in zip(head[1:], row[1:]):
                cells[label].setdefault(name, value)
    if not order:
        raise ToolkitError(f"{path}: no method table (a comparison's table.md, written by arl compare)")
    return order, cells


def _column(path: Path, cells: dict[str, dict[str, str]], wanted: str) -> str:
    names = list(dict.fromkeys(n for row in cells.values() for n in row))
    if wanted in names:
        return wanted
    starts = [n for n in names if n.startswith(wanted)]
    if len(starts) != 1:
        raise ToolkitError(f"{path}: {'no' if not starts else 'more than one'} column {wanted!r}; "
                           f"its columns: {', '.join(names)}")
    return starts[0]


# -- the views --------------------------------------------------------------------------------------------
def view_table(files: list[Path], options: list[str]) -> str:
    if len(files) != 1 or not options:
        raise ToolkitError("table: needs one file and its columns (table FILE | COLUMN; COLUMN)")
    path = files[0]
    order, cells = method_rows(path)
    columns = [_column(path, cells, c.strip()) for c in options[0].split(";") if c.strip()]
    rows = order
    for option in options[1:]:
        key, _, value = option.partition(":")
        if key.strip() != "rows":
            raise ToolkitError(f"table: unknown option {option.strip()!r} (known: rows: LABEL; LABEL)")
        rows = [r.strip() for r in value.split(";") if r.strip()]
        unknown = [r for r in rows if r not in cells]
        if unknown:
            raise ToolkitError(f"{path}: no method {', '.join(unknown)}; its methods: {', '.join(order)}")
    lines = ["| method | " + " | ".join(columns) + " |", "|" + "---|" * (len(columns) + 1)]
    lines += [f"| {r} | " + " | ".join(cells[r].get(c, "-") for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def view_verdict(files: list[Path], options: list[str]) -> str:
    if len(files) != 1 or options:
        raise ToolkitError("verdict: needs one file (verdict FILE)")
    text = _read_text(files[0])
    if "## Verdict\n\n" not in text:
        raise ToolkitError(f"{files[0]}: no verdict (a comparison's table.md, written by arl compare)")
    return text.split("## Verdict\n\n", 1)[1].split("\n\n", 1)[0].strip() + "\n"


def _env_row(data: dict[str, Any]) -> list[tuple[str, str]]:
    rows = []
    for stage, f in sorted(data["figures"].items()):
        what = "2D env, 3 moving obstacles" if stage == "2d" else "3D env (KUKA, PyBullet)"
        rows.append((what, f"{f['env_cpu_steps_per_s']:,.0f} control steps/s on one core (the simulator's own "
                           f"calls: {f['raw_sim_us_per_step']:.0f} us of {f['env_cpu_us_per_step']:.0f} us a step)"))
    return rows


def _mpc_row(data: dict[str, Any]) -> list[tuple[str, str]]:
    cases = {c["stage"]: c for c in data["figures"]["arm_cases"] if c["horizon"] == 10}
    parts = [f"{stage.upper()} {c['arm_step']['median_ms']:.2f} ms median ({c['ratio_step_over_raw']:.1f}x raw "
             f"OSQP's {c['raw_osqp']['median_ms']:.2f} ms on the same QP)" for stage, c in sorted(cases.items())]
    cvxpy = " / ".join(f"{c['cvxpy']['median_ms']:.2f}" for _, c in sorted(cases.items()))
    return [("whole-arm MPC control step, 3 moving obstacles, H = 10",
             ", ".join(parts) + f"; CVXPY's own `problem.solve` {cvxpy} ms")]


def _hybrid_row(data: dict[str, Any]) -> list[tuple[str, str]]:
    f = data["figures"]
    return [(f"hybrid training against PPO+SMDP, one core, `{f['preset']}`, {f['stage'].upper()}",
             f"{f['ratio_hybrid_over_smdp']:.2f}x ({f['ppo-smdp-mpc_steps_per_s']:,.0f} against "
             f"{f['ppo-smdp_steps_per_s']:,.0f} env steps/s, {f['steps']:,} steps, median of {f['repeats']})")]


def _cores_row(data: dict[str, Any]) -> list[tuple[str, str]]:
    f = data["figures"]
    by_algo: dict[str, list[str]] = {}
    for row in f["rows"]:
        by_algo.setdefault(row["algo"], []).append(f"{row['ratio_async_over_serial']:.2f}x ({row['stage'].upper()})")
    return [(f"two env copies in two processes against one, `{f['preset']}`",
             "; ".join(f"{algo} {' / '.join(parts)}" for algo, parts in by_algo.items()))]


def _throughput_row(data: dict[str, Any]) -> list[tuple[str, str]]:
    f = data["figures"]
    per_round = ", ".join(f"{r:.2f}" for r in f["ratio_per_round"])
    return [("our PPO against Stable-Baselines3's on the same task and settings",
             f"{f['ratio_cpu']:.2f}x in CPU time, {f['ratio']:.2f}x wall (one core, median of {f['rounds']} "
             f"rounds of {f['steps']:,} steps; per round, wall: {per_round})")]


#: how each benchmark's JSON becomes rows of the speed table: (what, figure) pairs
SPEED_ROWS: dict[str, Callable[[dict[str, Any]], list[tuple[str, str]]]] = {
    "env": _env_row, "mpc": _mpc_row, "hybrid": _hybrid_row, "cores": _cores_row, "throughput": _throughput_row}


def view_speed(files: list[Path], options: list[str]) -> str:
    if not files or options:
        raise ToolkitError("speed: needs the benchmark files (speed FILE.json ...)")
    rows, machines = [], []
    for path in files:
        data = _read_json(path)
        name = data.get("benchmark")
        if name not in SPEED_ROWS or "figures" not in data:
            raise ToolkitError(f"{path}: not a benchmark file of {', '.join(SPEED_ROWS)} "
                               "(written by arl bench NAME --json)")
        load = data.get("load_average")
        busy = f"; load average {load:.1f} at its end" if load is not None else ""
        try:
            rows += [(what, figure + busy, data["command"]) for what, figure in SPEED_ROWS[name](data)]
        except (KeyError, TypeError, IndexError) as err:
            raise ToolkitError(f"{path}: the {name} benchmark's figures lack {err}") from None
        machine = describe_machine(data.get("machine"))
        if machine not in machines:
            machines.append(machine)
    lines = [f"Measured on {'; '.join(machines)}; one torch thread per process. A load average above "
             "zero is other work on the same cores, and slows the figures beside it.", "",
             "| what | figure | command |", "|---|---|---|"]
    lines += [f"| {what} | {figure} | `{command}` |" for what, figure, command in rows]
    return "\n".join(lines) + "\n"


def view_record(files: list[Path], options: list[str]) -> str:
    if len(files) != 1 or options:
        raise ToolkitError("record: needs one checkpoint record (record checkpoints/NAME.json)")
    from arl.shared.experiments.shipped import read_record

    data = read_record(files[0])
    kinds: dict[str, list[bool]] = {}
    for name, e in data["episodes"].items():
        kinds.setdefault(re.sub(r"-\d+$", "", name), []).append(bool(e["success"]))
    agg = data["aggregate"]
    head = ["episodes", "success", "collisions", *kinds]
    cells = [str(agg["episodes"]), f"{100 * agg['success_rate']:.1f} %", f"{100 * agg['collision_rate']:.1f} %",
             *(f"{sum(v)}/{len(v)}" for v in kinds.values())]
    return (f"`{data['command']}`, evaluated on `{data['suite']}` on {describe_machine(data['machine'])}:\n\n"
            "| " + " | ".join(head) + " |\n" + "|" + "---|" * len(head) + "\n| " + " | ".join(cells) + " |\n")


VIEWS: dict[str, Callable[[list[Path], list[str]], str]] = {
    "table": view_table, "verdict": view_verdict, "speed": view_speed, "record": view_record}


# -- documents ------------------------------------------------------------------------------------------
def render(spec: str, root: Path) -> str:
    """The text of one block, from its marker's ``VIEW FILE ... | OPTIONS``."""
    head, *options = spec.split("|")
    words = head.split()
    if not words or words[0] not in VIEWS:
        raise ToolkitError(f"results block {spec!r}: unknown view; known: {', '.join(VIEWS)}")
    return VIEWS[words[0]]([root / w for w in words[1:]], options)


def _outside_blocks(text: str) -> list[tuple[int, str]]:
    """(line number, line) of every line outside results blocks and fenced code."""
    lines, inside, fenced = [], False, False
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("<!-- results:"):
            inside = True
        elif line.startswith("<!-- /results -->"):
            inside = False
        elif line.startswith("```"):
            fenced = not fenced
        elif not inside and not fenced:
            lines.append((number, line))
    return lines


def stray_figures(text: str) -> list[tuple[int, str]]:
    """(line number, figure) of every measured figure written outside a results block."""
    out = []
    for number, line in _outside_blocks(text):
        for setting in SETTINGS:
            line = line.replace(setting, "")
        out += [(number, m.group(0)) for m in FIGURE.finditer(re.sub(r"`[^`]*`", "", line))]
    return out


def fill(text: str, root: Path) -> str:
    """``text`` with every results block rendered from its files."""
    return BLOCK.sub(lambda m: f"<!-- results: {m['spec']} -->\n{render(m['spec'], root)}<!-- /results -->", text)


def check_text(text: str, root: Path, name: str = "README.md", strict: bool = True) -> list[str]:
    """Every disagreement of a document with its results files, one line each (empty: they agree).

    ``strict``: also every measured figure written outside a results block.
    """
    problems = []
    for k, m in enumerate(BLOCK.finditer(text), 1):
        if render(m["spec"], root) != m["body"]:
            line = text[:m.start()].count("\n") + 1
            problems.append(f"{name}:{line}: results block {k} ({m['spec'].strip()}) differs from its files")
    if strict:
        problems += [f"{name}:{line}: figure {fig!r} outside a results block" for line, fig in stray_figures(text)]
    return problems


def main(argv: list[str] | None = None) -> int:
    """``python -m arl.shared.experiments.readme --write | --check``."""
    parser = argparse.ArgumentParser(prog="python -m arl.shared.experiments.readme",
                                     description="Fill the documents' results blocks from docs/results/ and the "
                                                 "checkpoint records, or check that they agree.")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--write", action="store_true", help="render every results block from its files")
    what.add_argument("--check", action="store_true", help="report blocks that differ and figures outside blocks")
    parser.add_argument("--root", help="the checkout (default: the one the toolkit runs from)")
    args = parser.parse_args(argv)
    try:
        root = Path(args.root) if args.root else repository_root()
        problems = []
        for name, strict in DOCUMENTS.items():
            path = root / name
            text = _read_text(path)
            if args.write:
                filled = fill(text, root)
                if filled != text:
                    path.write_text(filled)
                    print(f"{name}: results blocks rewritten")
                text = filled
            problems += check_text(text, root, name, strict)
    except ToolkitError as err:
        print(f"arl: error: {err}", file=sys.stderr)
        return 2
    for problem in problems:
        print(problem)
    if problems and args.check:
        print("the documents disagree with their results files: remake the files (make results) or run "
              "python -m arl.shared.experiments.readme --write")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
