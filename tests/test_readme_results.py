"""Tests of shared/experiments/readme.py: the README's figures are its results files', and a change on either
side, or a figure typed outside a results block, is caught."""

import re
import shutil
from pathlib import Path

import pytest
from arl.shared.errors import ToolkitError
from arl.shared.experiments.readme import (
    BLOCK,
    DOCUMENTS,
    check_text,
    fill,
    main,
    markdown_tables,
    render,
    repository_root,
    stray_figures,
)

ROOT = repository_root()


def test_the_documents_agree_with_their_results_files(capsys):
    assert main(["--check"]) == 0, capsys.readouterr().out
    readme = (ROOT / "README.md").read_text()
    specs = [m["spec"] for m in BLOCK.finditer(readme)]
    assert any(s.startswith("speed ") for s in specs) and sum(s.startswith("table ") for s in specs) >= 4
    for name in DOCUMENTS:
        text = (ROOT / name).read_text()
        for m in BLOCK.finditer(text):  # every block is filled, none left empty
            assert m["body"].strip(), f"{name}: empty results block {m['spec']}"


def test_write_fills_an_emptied_block_with_exactly_what_was_committed():
    readme = (ROOT / "README.md").read_text()
    emptied = BLOCK.sub(lambda m: f"<!-- results: {m['spec']} -->\n<!-- /results -->", readme)
    assert emptied != readme and check_text(emptied, ROOT) != []
    assert fill(emptied, ROOT) == readme


def _first_table_block(text):
    return next(m for m in BLOCK.finditer(text) if m["spec"].startswith("table "))


def test_a_changed_figure_in_the_readme_is_caught():
    readme = (ROOT / "README.md").read_text()
    block = _first_table_block(readme)
    body = block["body"]
    figure = re.search(r"\d+\.\d", body)
    changed = body[:figure.start()] + str((int(figure[0][0]) + 1) % 10) + body[figure.start() + 1:]
    edited = readme[:block.start("body")] + changed + readme[block.end("body"):]
    problems = check_text(edited, ROOT)
    assert len(problems) == 1 and "results block 1" in problems[0] and block["spec"].strip() in problems[0]


def test_a_changed_results_file_is_caught(tmp_path):
    readme = (ROOT / "README.md").read_text()
    spec = _first_table_block(readme)["spec"]
    source = spec.split()[1]
    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    shutil.copytree(ROOT / "checkpoints", tmp_path / "checkpoints", ignore=shutil.ignore_patterns("*.pt"))
    assert check_text(readme, tmp_path) == []  # the copy agrees
    path = tmp_path / source
    text = path.read_text()
    row = next(line for line in text.splitlines() if line.startswith("| PPO+SMDP+MPC |"))
    cells = row.split(" | ")
    cells[2] = "1" + cells[2]   # the success rate, after the method and its runs
    path.write_text(text.replace(row, " | ".join(cells)))
    problems = check_text(readme, tmp_path)
    assert problems and all(source in p for p in problems)


def test_a_figure_typed_outside_a_results_block_is_caught():
    text = ("Intro.\n\n<!-- results: verdict docs/results/compare_quick_2d.md -->\n"
            + render("verdict docs/results/compare_quick_2d.md", ROOT) + "<!-- /results -->\n\n"
            "The hybrid wins with 95 % intervals.\n\n```bash\narl bench env  # 16,300 steps/s, 61 us\n```\n")
    assert check_text(text, ROOT) == []  # inside a block, a setting (95 %) and code are not typed figures
    for typed, figure in (("it scores 93.9 % here", "93.9 %"), ("2.26x faster", "2.26x"), ("0.61 ms a step", "0.61 ms"),
                          ("8 us of 61 us", "8 us")):
        problems = check_text(text + typed + "\n", ROOT)
        assert problems and f"figure {figure!r} outside a results block" in problems[0], typed
    assert stray_figures("a `0.5 ms` in inline code, and 200,000 steps") == []


def test_tables_are_read_by_header_and_a_bad_block_is_one_clear_error(capsys):
    tables = markdown_tables("| method | a (%) |\n|---|---|\n| X | 1.0 |\n\ntext\n| k | v |\n|---|---|\n| y | 2 |\n")
    assert tables == [[["method", "a (%)"], ["X", "1.0"]], [["k", "v"], ["y", "2"]]]
    for spec, says in (("nope docs/results/compare_quick_2d.md", "unknown view"),
                       ("table docs/results/compare_quick_2d.md | no such column", "no column 'no such column'"),
                       ("table docs/results/compare_quick_2d.md | success rate (%) | rows: SAC", "no method SAC"),
                       ("table docs/results/missing.md | success rate (%)", "cannot read the results file"),
                       ("speed docs/results/compare_quick_2d.md", "not JSON")):
        with pytest.raises(ToolkitError, match=re.escape(says)):
            render(spec, ROOT)
    assert main(["--check", "--root", "/nonexistent"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("arl: error: ")


def test_the_readme_configuration_table_lists_every_section_with_its_field_count():
    import dataclasses
    import re
    import typing

    from arl.shared.control.config import ArmMPCConfig, PointMPCConfig
    from arl.shared.runs.config import TrainConfig

    sections = {"(top)": [TrainConfig], "hybrid.mpc": [ArmMPCConfig, PointMPCConfig]}

    def walk(cls, path):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            for candidate in (hints[f.name], *getattr(hints[f.name], "__args__", ())):
                if dataclasses.is_dataclass(candidate) and f"{path}{f.name}" != "hybrid.mpc":
                    sections[f"{path}{f.name}"] = [candidate]
                    walk(candidate, f"{path}{f.name}.")
    walk(TrainConfig, "")
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = text[text.index("## Configuration"):]
    rows = {}
    for line in block.splitlines():
        match = re.match(r"\| (`[\w.]+`|\(top\)) \| (.+?) \| ([\d /]+) \|", line)
        if match:
            rows[match.group(1).strip("`")] = (match.group(2), match.group(3))
    assert set(rows) == set(sections), set(rows) ^ set(sections)
    for key, classes in sections.items():
        named, counts = rows[key]
        assert all(f"`{cls.__name__}`" in named for cls in classes), (key, named)
        assert [int(n) for n in counts.split("/")] == [len(dataclasses.fields(cls)) for cls in classes], key
