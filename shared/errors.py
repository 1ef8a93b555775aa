"""Errors the toolkit raises for bad input; the CLI turns them into one line and exit status 2."""


class ToolkitError(Exception):
    """A user-facing problem (bad file, bad option) with a message that names the fix."""


class ScenarioError(ToolkitError):
    """A scenario or suite file is malformed; the message names file, scenario and field."""
