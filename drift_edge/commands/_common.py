"""Argument helpers shared by subcommands."""
from __future__ import annotations

import argparse

from ..models import list_models, list_presets


def add_preset(p: argparse.ArgumentParser, default: str = "tiny") -> None:
    p.add_argument("--preset", default=default,
                   help=f"model preset: {', '.join(list_presets())} (default: {default})")


def add_arch(p: argparse.ArgumentParser, default: str = "all") -> None:
    p.add_argument("--arch", default=default,
                   help=f"architecture(s), comma separated: {', '.join(list_models())} or all "
                        f"(default: {default})")


def add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH", default=None, help="also write machine-readable JSON here")
