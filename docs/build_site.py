"""Build the documentation site: ``python docs/build_site.py`` (``make docs``).

1. stage the pages under ``build/docs``: the README as the home page, the tutorials' README (its
   overview, its paper-to-code map and its glossary as three pages), the pages of ``docs/pages``,
   the problem set, ``docs/compare.md`` and the results files, an API reference page per layer;
2. run every tutorial as a notebook in quick mode (``tutorials/notebooks.py``) into
   ``build/notebooks`` -- a notebook newer than its tutorial and the tutorials' support modules
   is reused -- and stage the executed notebooks, outputs and pictures included;
3. write ``build/mkdocs.yml`` (it inherits ``mkdocs.yml`` and lists every tutorial) and run
   ``mkdocs build --strict`` into ``build/site``.

``--no-execute`` stages notebooks without running them (their code, no outputs: a quick check of
the site's structure). Open ``build/site/index.html`` in a browser.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "build"
STAGE = BUILD / "docs"
NOTEBOOKS = BUILD / "notebooks"
TUTORIALS = sorted((ROOT / "tutorials").glob("[0-9][0-9]_*.py"))
SUPPORT = [ROOT / "tutorials" / name for name in ("expected_output.py", "tutorial_setup.py", "by_hand.py",
                                                  "notebooks.py")]

#: the API reference: one page per layer, the modules on it
API = {
    "task": ("Task: the env, its observation and reward", ["arl.shared.task.env", "arl.shared.task.observation",
                                                            "arl.shared.task.reward", "arl.shared.task.suites",
                                                            "arl.shared.task.curriculum"]),
    "control": ("Control: options, MPC, hybrid", ["arl.shared.control.options", "arl.shared.control.mpc_model",
                                                   "arl.shared.control.arm_mpc", "arl.shared.control.hybrid",
                                                   "arl.shared.control.config"]),
    "rl": ("Learning: PPO, SMDP, networks, behaviour cloning", ["arl.shared.rl.ppo", "arl.shared.rl.smdp",
                                                                 "arl.shared.rl.networks", "arl.shared.rl.imitation"]),
    "runs": ("Runs: configuration, training, demonstrations, evaluation",
             ["arl.shared.runs.config", "arl.shared.runs.training", "arl.shared.runs.demonstrations",
              "arl.shared.runs.evaluation"]),
    "worlds": ("Worlds: the contract and the two stages", ["arl.shared.world.contract", "arl.stage1_2d.world",
                                                           "arl.stage2_3d.world"]),
}


def title_of(script: Path) -> str:
    """A tutorial's title: its first markdown heading without the "Tutorial NN:" prefix."""
    for line in script.read_text().splitlines():
        match = re.match(r"# # Tutorial \d+: (.*)", line)
        if match:
            return match.group(1)
    return script.stem


def section(text: str, heading: str) -> str:
    """The body of the ``## heading`` section of a markdown text."""
    return text.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]


def rewrite_links(text: str, known: set[str]) -> str:
    """Markdown links to repository files that are not pages of the site become code spans (a site page
    cannot link to a source file); images under docs/ point at their staged copies."""
    text = re.sub(r"\]\(docs/(replay_[23]d\.gif)\)", r"](\1)", text)

    def link(match):
        label, target = match.group(1), match.group(2)
        if re.match(r"[a-z]+://", target) or target.startswith("#") or target.split("#")[0] in known:
            return match.group(0)
        return f"{label} (`{target}`)"
    return re.sub(r"(?<!!)\[([^\]]+)\]\(([^)]+)\)", link, text)


def stage_pages() -> None:
    if STAGE.exists():
        shutil.rmtree(STAGE)
    (STAGE / "tutorials").mkdir(parents=True)
    (STAGE / "results").mkdir()
    (STAGE / "api").mkdir()
    pages = {"index.md", "tutorials/index.md", "paper-to-code.md", "glossary.md", "pitfalls.md", "problems.md",
             "compare.md", "results/index.md"}
    for gif in ("replay_2d.gif", "replay_3d.gif"):
        shutil.copy(ROOT / "docs" / gif, STAGE / gif)
    (STAGE / "index.md").write_text(rewrite_links((ROOT / "README.md").read_text(), pages))
    readme = (ROOT / "tutorials" / "README.md").read_text()
    overview = readme.split("## Paper-to-code map", 1)[0]
    links = "\n".join(f"* [{script.name[:2]} {title_of(script)}]({script.stem}.ipynb)" for script in TUTORIALS)
    (STAGE / "tutorials" / "index.md").write_text(
        overview + "\n## The tutorials on this site\n\nEach page is the tutorial run as a notebook in quick mode, "
        "with the outputs and pictures of that run.\n\n" + links + "\n\nSee also the [paper-to-code map]"
        "(../paper-to-code.md), the [glossary](../glossary.md), the [common pitfalls](../pitfalls.md) and the "
        "[problem set](../problems.md).\n")
    (STAGE / "paper-to-code.md").write_text("# Paper to code\n" + section(readme, "Paper-to-code map"))
    (STAGE / "glossary.md").write_text("# Glossary\n" + section(readme, "Glossary"))
    (STAGE / "pitfalls.md").write_text((ROOT / "docs" / "pages" / "pitfalls.md").read_text())
    (STAGE / "problems.md").write_text((ROOT / "tutorials" / "problems" / "README.md").read_text())
    (STAGE / "compare.md").write_text(rewrite_links((ROOT / "docs" / "compare.md").read_text(), pages))
    results = sorted((ROOT / "docs" / "results").glob("*.md"))
    lines = ["# Measured results", "", "Each table is a file under `docs/results/`, written by the command in "
             "the Makefile's `results` target (`make results`); the README's figures are filled from them.", ""]
    for md in results:
        png = md.with_suffix(".png")
        lines += [f"## {md.stem}", "", md.read_text().strip(), ""]
        if png.exists():
            shutil.copy(png, STAGE / "results" / png.name)
            lines += [f"![{md.stem}]({png.name})", ""]
    (STAGE / "results" / "index.md").write_text("\n".join(lines))
    # the API reference reads the sources through a package tree griffe can walk (the editable install's
    # import hook is not a folder it can search): build/api_src/arl/{shared,stage1_2d,stage2_3d}
    api_src = BUILD / "api_src" / "arl"
    if api_src.parent.exists():
        shutil.rmtree(api_src.parent)
    api_src.mkdir(parents=True)
    (api_src / "__init__.py").write_text('"""The ARL Toolkit."""\n')
    for folder in ("shared", "stage1_2d", "stage2_3d"):
        (api_src / folder).symlink_to(ROOT / folder, target_is_directory=True)
    for name, (title, modules) in API.items():
        body = [f"# {title}", ""] + [f"::: {module}\n" for module in modules]
        (STAGE / "api" / f"{name}.md").write_text("\n".join(body))


def stage_notebooks(execute: bool) -> None:
    import jupytext
    import nbformat

    NOTEBOOKS.mkdir(parents=True, exist_ok=True)
    newest_support = max(p.stat().st_mtime for p in SUPPORT)
    stale = [s for s in TUTORIALS if not (NOTEBOOKS / f"{s.stem}.ipynb").exists()
             or (NOTEBOOKS / f"{s.stem}.ipynb").stat().st_mtime < max(s.stat().st_mtime, newest_support)]
    if execute and stale:
        numbers = [s.name[:2] for s in stale]
        print(f"executing {len(stale)} tutorial(s) as notebooks: {' '.join(numbers)}", flush=True)
        subprocess.run([sys.executable, str(ROOT / "tutorials" / "notebooks.py"), "--quick", "--into",
                        str(NOTEBOOKS), *numbers], check=True)
    for script in TUTORIALS:
        target = STAGE / "tutorials" / f"{script.stem}.ipynb"
        executed = NOTEBOOKS / f"{script.stem}.ipynb"
        if execute or executed.exists():
            shutil.copy(executed, target)
        else:
            nbformat.write(jupytext.read(script), target)


def write_config() -> Path:
    import yaml

    base = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    nav = []
    for entry in base["nav"]:
        if isinstance(entry, dict) and "Tutorials" in entry:
            entry = {"Tutorials": list(entry["Tutorials"]) + [
                {f"{s.name[:2]} {title_of(s)}": f"tutorials/{s.stem}.ipynb"} for s in TUTORIALS]}
        nav.append(entry)
    config = {"INHERIT": "../mkdocs.yml", "docs_dir": "docs", "site_dir": "site", "nav": nav}
    path = BUILD / "mkdocs.yml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-execute", action="store_true", help="stage the notebooks without running them")
    args = parser.parse_args(argv)
    stage_pages()
    stage_notebooks(execute=not args.no_execute)
    config = write_config()
    # run from build/: mkdocs-jupyter keeps its cache in the working folder's .cache
    subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--clean", "-f", str(config)],
                   check=True, cwd=BUILD)
    print(f"site: {BUILD / 'site' / 'index.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
