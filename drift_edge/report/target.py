"""The report's section "On the Arm target": which artifact of an export to copy to an Arm board,
the one command that benches it there, whether a board's results are already merged in, and what
``drift-edge-deploy crosscheck`` found when the x86-exported ONNX artifacts ran on another CPU's
kernels (docs/arm.md).

A runtime built for another CPU family than the one it was measured on (``catalog.BackendInfo.
target_machines``: ExecuTorch + XNNPACK targets aarch64) has its parity and retention checked
anywhere (they are arithmetic), but its latency only counts from its target: results from the
board merge into the same report (``drift-edge report --results here.json board.json``), kept per
host, and only those are ranked. ONNX artifacts run on the board's own kernels (ONNX Runtime's
aarch64 MLAS), whose int8 arithmetic is not x86's: the crosscheck results (``--crosscheck``) say
whether parity and retention hold there. An emulated host's rows are correctness only: no time of
theirs is shown."""
from __future__ import annotations

from .. import catalog
from ..crosscheck import row_passed
from .document import Markup, Section, Table
from .formatting import fmt_pts
from .studies import load_study
from .variants import MeasuredVariant


def _targets_another_cpu(runtime) -> bool:
    i = catalog.info(runtime) if isinstance(runtime, str) else None
    return bool(i is not None and i.target_machines)


def _target_runtimes(manifests: dict) -> list[str]:
    return sorted({a["runtime"] for m in manifests.values() for a in m.get("artifacts", [])
                   if _targets_another_cpu(a.get("runtime"))})


def load_crosscheck(path, presets: list[str]) -> dict | None:
    """The ``drift-edge-deploy crosscheck`` results at ``path``, validated
    (:func:`drift_edge.crosscheck.validate_results`), with only the rows of ``presets``; None when
    ``path`` does not exist (the default is optional) or holds no row of them."""
    from ..crosscheck import validate_results
    doc = load_study(path, "crosscheck results", validate_results, "drift-edge-deploy crosscheck")
    if doc is None:
        return None
    rows = [r for r in doc["rows"] if r["preset"] in presets]
    return {**doc, "rows": rows} if rows else None


def _pte_rows(manifests: dict, variants: list[MeasuredVariant], rts: list[str]) -> list[list[str]]:
    rows = []
    for key, m in sorted(manifests.items()):
        for a in m.get("artifacts", []):
            if a.get("runtime") not in rts or not a.get("sha256"):
                continue
            on_board = sorted({v.host for v in variants if v.runtime == a["runtime"] and v.precision == a["precision"]
                               and v.arch == m.get("arch") and v.preset == m.get("preset") and v.latency_note is None
                               and v.by_threads})
            rows.append([key, f"{m.get('_dir', key)}/{a['path']}", a["precision"], a.get("status", "-"),
                         "-" if a.get("accuracy_delta") is None else fmt_pts(a["accuracy_delta"]),
                         ", ".join(on_board) or "not yet"])
    return rows


def _retention_cell(r: dict | None) -> str:
    """Drop in points with its 95 % interval, the verdict and n (validated fields only)."""
    if r is None:
        return "—"
    lo, hi = r["drop_ci_pts"]
    return f"{r['drop_pts']:+.2f} pts [{lo:+.2f}, {hi:+.2f}], {r.get('verdict') or 'no verdict'}, n={r['n']}"


def _host_cell(host: dict, emulated: bool = True) -> str:
    """CPU model and host class, and (``emulated``) "emulated (...): correctness only" for an
    emulated host."""
    from ..console import cpu_name
    cell = f"{cpu_name(host.get('cpu_model'))} ({host.get('host_class') or 'unknown class'})"
    if emulated and host.get("emulated") is True:
        cell += f"; emulated ({host.get('emulator') or 'emulator'}): correctness only"
    return cell


def _crosscheck_row(r: dict, host: str, manifests: dict) -> tuple[list[str], str]:
    """One table row of a crosscheck result and its CSS class; a row whose artifact the export no
    longer holds (another sha256) is marked stale."""
    m = manifests.get(f"{r['preset']}/{r['arch']}")
    key = (r["runtime"], r["precision"])
    now = None if m is None else next((a.get("sha256") for a in m.get("artifacts", [])
                                       if (a.get("runtime"), a.get("precision")) == key), None)
    if r.get("parity") is not None:
        p = r["parity"]
        vs = f"fp32 max |Δ| {p['max_abs_diff']:.2e} on {p['n']} (≤ {p['atol']:g})"
    else:
        g = r["agreement"]
        vs = f"int8 top-1 {100 * g['top1_agreement']:.2f} % ({g['n_differ']} of {g['n']} differ)"
    ok = row_passed(r)
    check = "ok" if ok else "FAILED"
    if m is not None and now != r["sha256"]:
        check += " (stale: exported again since)"
    cells = [host, f"{r['preset']}/{r['arch']}", r["path"], r["precision"], vs, _retention_cell(r["retention_target"]),
             _retention_cell(r["retention_reference_host"]), check]
    return cells, "meets" if ok else "misses"


def _crosscheck_parts(sec: Section, doc: dict, source: str | None, manifests: dict) -> None:
    host = doc["host"]
    ref = doc["reference"]
    ref_host = _host_cell(ref["host"], emulated=False) if ref["host"].get("cpu_model") else "the x86 host"
    sec.paragraphs.append(Markup(
        "Checked on this CPU's kernels{source}: `drift-edge-deploy crosscheck` loaded the "
        "x86-exported ONNX artifacts (sha256-verified, the very files of the reference) on "
        "{host} and compared them with the reference bundle made on {ref_host}: "
        "fp32 logits within the tolerance on the parity samples, int8 top-1 agreement with x86's int8 of at least "
        "99 %, and the int8 accuracy retention "
        "against fp32 PyTorch on the held-out samples, judged by the same rule as everywhere (a drop beyond "
        "{tol:g} pts fails only when significant) beside the x86 retention on the same samples.").format(
        source=f" ({source})" if source else "", host=_host_cell(host, emulated=False), ref_host=ref_host,
        tol=ref["tolerance_pts"]))
    if host.get("emulated") is True:
        sec.paragraphs.append(
            f"This host was emulated ({host.get('emulator') or 'emulator'}): the outputs are the Arm kernels' "
            "(correctness), its times measure the emulator and are not shown; latency counts from a real board only.")
    if doc["passed"] is not True:
        sec.bullets += [f"crosscheck FAILED: {f}" for f in doc["failures"]]
    rows, classes = [], []
    cell = _host_cell(host)
    for r in doc["rows"]:
        cells, cls = _crosscheck_row(r, cell, manifests)
        rows.append(cells)
        classes.append(cls)
    sec.tables.append(Table("Checked on this CPU's kernels",
                            ["host", "export", "artifact", "precision", "vs x86 (fp32 max |Δ| / int8 top-1)",
                             "retention on this CPU (drop [95 % CI], verdict, n)", "retention on x86 (same)",
                             "check"], rows, classes))


def _has_onnx(manifests: dict) -> bool:
    return any(a.get("runtime") == "onnxruntime" and a.get("sha256")
               for m in manifests.values() for a in m.get("artifacts", []))


def arm_target_section(manifests: dict, variants: list[MeasuredVariant], exports_dir,
                       crosscheck: dict | None = None, crosscheck_source: str | None = None) -> Section | None:
    """None where no export holds an artifact built for another CPU family and no crosscheck
    results (:func:`load_crosscheck`) are given."""
    rts = _target_runtimes(manifests)
    pte_rows = _pte_rows(manifests, variants, rts) if rts else []
    if not pte_rows and crosscheck is None:
        return None
    sec = Section("On the Arm target", anchor="arm-target")
    root = exports_dir or "exports"
    presets = sorted({m.get("preset") for m in manifests.values() if m.get("preset")}) or sorted(
        {r["preset"] for r in (crosscheck or {}).get("rows", [])})
    preset = presets[0] if presets else "tiny"
    archs = ",".join(sorted({m.get("arch") for m in manifests.values() if m.get("arch")})) or "all"
    if pte_rows:
        sec.paragraphs.append(
            "These artifacts are built for an Arm CPU. Their parity and accuracy retention were checked where they "
            "were exported (arithmetic, the same on the board); a latency measured on another CPU is labelled "
            f"'{catalog.info(rts[0]).off_target}' and never ranked. Copy the export folder (the manifest, the file "
            "and its sha256 travel together) to the board and bench it there:")
        sec.bullets += [Markup(b).format(root=root, preset=preset, archs=archs, rts=",".join(rts)) for b in (
            "`rsync -a {root}/{preset}/ board:drift-edge/exports/{preset}/` (each `<arch>/` holds manifest.json, "
            "model.pte, model.int8-static.pte)",
            "on the board: `pip install -c constraints-cpu.txt -e '.[executorch]'` (aarch64 wheels: torch, "
            "onnxruntime, executorch; see docs/executorch.md)",
            "`drift-edge bench --exports exports --preset {preset} --arch {archs} --runtime {rts} "
            "--threads 1,2,4 --json board.json`",
            "where the time goes there: `drift-edge profile --exports exports --preset {preset} --arch {archs} "
            "--runtime {rts} --threads 1,2,4` (ExecuTorch's event trace, per layer)",
            "back here: `drift-edge report --results <these results> board.json` (results stay per host; the board's "
            "are ranked)")]
    if crosscheck is not None or _has_onnx(manifests):
        sec.bullets += [Markup(b).format(root=root, preset=preset) for b in (
            "ONNX on the board's kernels: here `drift-edge reference --exports {root} --preset {preset} --out "
            "reference` (held-out samples, fp32 PyTorch and this host's ONNX Runtime logits; docs/arm.md)",
            "deploy ONNX with the slim install: `pip install drift-edge-runtime` (numpy + onnxruntime; "
            "docs/deploy.md), then `drift-edge-deploy crosscheck --exports exports --reference reference --json "
            "crosscheck.json` (the export folder and the bundle copied together)",
            "back here: `drift-edge report --crosscheck crosscheck.json` (the table below)")]
    if pte_rows:
        sec.tables.append(Table("Artifacts to copy", ["export", "file", "precision", "status", "Δ accuracy",
                                                      "benched on the target"], pte_rows))
    if crosscheck is not None:
        _crosscheck_parts(sec, crosscheck, crosscheck_source, manifests)
    return sec
