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


def write_study(out, stem: str, report: dict, md: str, json_path=None) -> None:
    """Write ``<out>/<stem>.json`` and ``<stem>.md`` (and ``--json``) atomically, print the
    markdown and where it went."""
    from pathlib import Path

    from ..fileio import atomic_write_json, atomic_write_text

    out = Path(out)
    atomic_write_json(out / f"{stem}.json", report)
    atomic_write_text(out / f"{stem}.md", md)
    if json_path:
        atomic_write_json(json_path, report)
    print(md)
    print(f"wrote {out / f'{stem}.md'}, {out / f'{stem}.json'}" + (f", {json_path}" if json_path else ""))
