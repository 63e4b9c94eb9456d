"""Argument helpers of the deploy subcommands: standard library only (``drift_edge.commands._common``
imports the model code, which the slim install does not have)."""
from __future__ import annotations

import argparse


def positive_int(text) -> int:
    """argparse type: an integer >= 1; anything else is a usage error (exit 2, one line naming the flag)."""
    try:
        v = int(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {v}")
    return v


def add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH", default=None, help="also write machine-readable JSON here")
