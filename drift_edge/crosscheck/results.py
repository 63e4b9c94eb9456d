"""A crosscheck results document read back (``drift-edge report --crosscheck``): every field the
report reads, checked, bounded."""
from __future__ import annotations

from ..records import is_finite_number, is_int
from .bundle import KIND, MAX_ARTIFACTS, MAX_EXPORTS, SCHEMA_VERSION, retention_problems

MAX_ROWS = MAX_EXPORTS * MAX_ARTIFACTS


def validate_results(doc) -> list[str]:
    """Problems with a crosscheck results document (empty when it follows the schema): every field
    a reader (``drift-edge report``) uses, of its type, so a hostile file is refused, not run."""
    if not isinstance(doc, dict):
        return ["not a JSON object"]
    if doc.get("kind") != KIND:
        return [f"not a drift-edge crosscheck results file (kind must be {KIND!r})"]
    errs = []
    if not is_int(doc.get("schema_version")) or doc.get("schema_version") != SCHEMA_VERSION:
        errs.append(f"schema_version must be {SCHEMA_VERSION}")
    host = doc.get("host")
    if not isinstance(host, dict):
        errs.append("host must be an object")
    else:
        for k in ("cpu_model", "host_class", "machine"):
            if not isinstance(host.get(k), str):
                errs.append(f"host.{k} must be a string")
        if not isinstance(host.get("emulated"), bool):
            errs.append("host.emulated must be true or false")
        if host.get("emulator") is not None and not isinstance(host.get("emulator"), str):
            errs.append("host.emulator must be a string or null")
    ref = doc.get("reference")
    if not isinstance(ref, dict) or not isinstance(ref.get("host"), dict) or not is_finite_number(ref.get("tolerance_pts")) \
            or not isinstance(ref.get("sha256"), str):
        errs.append("reference must be an object with host, sha256 and tolerance_pts")
    elif any(not isinstance(v, str) for v in ref["host"].values()):
        errs.append("reference.host must hold strings only")
    if not isinstance(doc.get("passed"), bool):
        errs.append("passed must be true or false")
    fails = doc.get("failures")
    if not isinstance(fails, list) or not all(isinstance(f, str) for f in fails):
        errs.append("failures must be a list of strings")
    elif doc.get("passed") is True and fails:
        errs.append("passed is true but failures are listed")
    rows = doc.get("rows")
    if not isinstance(rows, list) or len(rows) > MAX_ROWS:
        return errs + [f"rows must be a list of at most {MAX_ROWS} rows"]
    for i, r in enumerate(rows):
        w = f"rows[{i}]"
        if not isinstance(r, dict):
            errs.append(f"{w} must be an object")
            continue
        for k in ("preset", "arch", "path", "runtime", "precision", "sha256"):
            if not isinstance(r.get(k), str):
                errs.append(f"{w}.{k} must be a string")
        if not is_int(r.get("n")) or r["n"] < 1:
            errs.append(f"{w}.n must be a positive integer")
        p, g = r.get("parity"), r.get("agreement")
        if (p is None) == (g is None):
            errs.append(f"{w} must hold parity (fp32) or agreement (int8), one of them")
        if p is not None and not (isinstance(p, dict) and is_finite_number(p.get("max_abs_diff")) and is_finite_number(p.get("atol"))
                                  and is_finite_number(p.get("top1_agreement")) and isinstance(p.get("passed"), bool)
                                  and is_int(p.get("n"))):
            errs.append(f"{w}.parity must hold n, max_abs_diff, top1_agreement, atol and passed")
        if g is not None:
            if not (isinstance(g, dict) and is_finite_number(g.get("top1_agreement")) and is_int(g.get("n_differ"))
                    and is_int(g.get("n")) and is_finite_number(g.get("max_abs_diff")) and isinstance(g.get("passed"), bool)):
                errs.append(f"{w}.agreement must hold n, top1_agreement, n_differ, max_abs_diff and passed")
            elif r.get("retention_target") is None:
                errs.append(f"{w}.retention_target must be given for an int8 row")
        errs += retention_problems(r.get("retention_target"), f"{w}.retention_target")
        errs += retention_problems(r.get("retention_reference_host"), f"{w}.retention_reference_host")
        if r.get("timing_note") is not None and not isinstance(r.get("timing_note"), str):
            errs.append(f"{w}.timing_note must be a string")
    return errs
