"""Argument helpers shared by subcommands."""
from __future__ import annotations

import argparse
import math

from ..models import list_models, list_presets


# --- argparse types: a bad value is a usage error (exit 2, one line naming the flag) -----------
def _int(text) -> int:
    try:
        return int(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def int_range(lo: int, hi: int | None = None):
    """argparse type: an integer in ``lo..hi`` (inclusive; ``hi`` None: no upper bound)."""
    def parse(text) -> int:
        v = _int(text)
        if v < lo or (hi is not None and v > hi):
            want = f">= {lo}" if hi is None else f"in {lo}..{hi}"
            raise argparse.ArgumentTypeError(f"must be an integer {want}, got {v}")
        return v
    parse.__name__ = f"int_{lo}_{hi}"
    return parse


def positive_int(text) -> int:
    """argparse type: an integer >= 1 (``--rounds``, ``--n``, sample counts, epochs...)."""
    v = _int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {v}")
    return v


def non_negative_int(text) -> int:
    v = _int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {v}")
    return v


def float_range(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                hi_open: bool = False):
    """argparse type: a finite float within the bounds (NaN and +-inf are always refused)."""
    def parse(text) -> float:
        try:
            v = float(str(text).strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        below = lo is not None and (v <= lo if lo_open else v < lo)
        above = hi is not None and (v >= hi if hi_open else v > hi)
        if not math.isfinite(v) or below or above:
            raise argparse.ArgumentTypeError(f"must be a finite number {_describe(lo, hi, lo_open, hi_open)}, "
                                             f"got {text!r}")
        return v
    parse.__name__ = "float_range"
    return parse


def _describe(lo, hi, lo_open, hi_open) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return ""


positive_float = float_range(0.0, lo_open=True)          # finite and > 0 (budgets in ms, lr...)
non_negative_float = float_range(0.0)                    # finite and >= 0 (margins, tolerances)
positive_float.__name__, non_negative_float.__name__ = "positive_float", "non_negative_float"


def add_preset(p: argparse.ArgumentParser, default: str = "tiny") -> None:
    p.add_argument("--preset", default=default,
                   help=f"model preset: {', '.join(list_presets())} (default: {default})")


def add_recipe(p: argparse.ArgumentParser) -> None:
    from ..train import RECIPES
    p.add_argument("--recipe", choices=RECIPES, default=None,
                   help="training recipe: paper (the paper's: patience 5 on validation loss; DRIFT AdamW + label "
                        "smoothing + cosine, baselines Adam) or plateau (cosine, patience 5 on validation accuracy "
                        "after a minimum of epochs, lr 1e-3 at edge) (default: plateau for edge, paper otherwise)")


def add_arch(p: argparse.ArgumentParser, default: str = "all") -> None:
    p.add_argument("--arch", default=default,
                   help=f"architecture(s), comma separated: {', '.join(list_models())} or all "
                        f"(default: {default})")


def add_force(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true",
                   help="replace an existing output folder even when drift-edge did not write it (its files are "
                        "deleted); a plain file in the way is never deleted, even with --force")


def add_trust_code(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-code", action="store_true",
                   help="also load TorchScript and .pt2 artifacts this installation did not make: they are code "
                        "(TorchScript can read and write files, a .pt2 runs a shared library at load); README, "
                        "Security")


def add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH", default=None, help="also write machine-readable JSON here")


def check_study_outputs(out, stem: str, json_path=None) -> None:
    """Refuse (BadInput) before any work the files :func:`write_study` would fail to write."""
    from pathlib import Path

    from ..fileio import check_output_file

    for suffix in (".json", ".md"):
        check_output_file(Path(out) / f"{stem}{suffix}", flag="--out")
    if json_path:
        check_output_file(json_path)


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
