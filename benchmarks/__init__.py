"""The speed and memory benchmarks (``arl bench ...``); each module is also a script."""

import argparse


def at_least_one(text: str) -> int:
    """argparse type of a count (steps, repeats, rounds, episodes): a whole number >= 1, else a usage error."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value
