"""What every ``arl`` command checks before any work starts: seeds, counts, output paths, suites.

Each check raises :class:`~arl.shared.errors.ToolkitError` with a message that
names the option and the fix; :func:`arl.shared.cli.main` turns it into one line
``arl: error: ...`` and exit status 2.
"""

from __future__ import annotations

import sys
from pathlib import Path

from arl.shared.errors import ToolkitError

#: seeds go to numpy's seeders, which take 0 .. 2^32 - 1
MAX_SEED = 2**32 - 1
#: the most scenarios a command generates or runs at once (a suite of this many takes hours to evaluate)
MAX_SCENARIOS = 10_000


def check_seed(name: str, value: int | None) -> None:
    if value is not None and not 0 <= value <= MAX_SEED:
        raise ToolkitError(f"{name} must be 0 to {MAX_SEED} (numpy's seed range), got {value}")


def check_count(name: str, value: int | None, most: int | None = None) -> None:
    if value is not None and value < 1:
        raise ToolkitError(f"{name} must be >= 1, got {value}")
    if value is not None and most is not None and value > most:
        raise ToolkitError(f"{name} must be at most {most:,}, got {value}")


def check_out_file(path, what: str = "--out", suffixes: tuple[str, ...] | None = None,
                    inputs: tuple = ()) -> Path:
    """An output file that may be written: a good destination, not a run's own file, not an input."""
    from arl.shared.files import check_file_target
    from arl.shared.runs.checkpoints import run_file_owner

    path = check_file_target(path, what, suffixes)
    owner = run_file_owner(path)
    if owner is not None:
        raise ToolkitError(f"{what} {path} is a file of the training run {owner}; write elsewhere (a run's "
                           "config, progress, evaluation and checkpoints are training's own)")
    for given, name in inputs:
        if given and Path(given).resolve() == path.resolve():
            raise ToolkitError(f"{what} {path} is the {name} file read by this command; write elsewhere")
    return path


def check_out_folder(path, what: str = "--out") -> Path:
    from arl.shared.files import check_folder_target

    return check_folder_target(path, what)


def contact_checked(suite: list, source: str, args) -> list:
    """``suite`` refused if a scenario starts in contact, or with ``--allow-contact`` a warning per scenario."""
    from arl.shared.task.checks import check_contact, start_touching

    for line in check_contact(suite, source, allow=getattr(args, "allow_contact", False)):
        print(f"arl: warning: {line} (run anyway: --allow-contact)", file=sys.stderr)
    for line in start_touching(suite, source):
        print(f"arl: warning: {line}", file=sys.stderr)
    return suite


def stage_dim(stage: str) -> int:
    from arl.shared.world.stages import get_stage

    return get_stage(stage).dim
