"""Putting the report together: merge the inputs, collect the variants, recommend per profile,
assemble the document and write reports/<name>/ atomically (report.md, index.html, results.json,
PNG plots)."""
from __future__ import annotations

import os
from datetime import date
from pathlib import Path

from ..console import skipped_lines
from ..errors import BadInput, StorageError, storage_error, storage_message
from ..fileio import (atomic_write_json, atomic_write_text, check_output_dir, missing_parents, publish,
                      remove_empty_dirs, replace_dir, staging_dir)
from . import accuracy as acc
from .document import Banner, Image, ReportDoc, Section
from .target import arm_target_section, load_crosscheck
from .why_int8 import load_profile_results, why_int8_section
from .html import render_html
from .markdown import render_markdown
from .measured import apply_measured, source_line
from .studies import load_robustness, robustness_section
from .merge import (load_manifests, load_results_file, merge_results, stale_measurements, variant_label,
                    weights_of)
from .plots import make_plots
from .constraints import Constraint, host_class_warnings, resolve_profiles
from .recommendations import make_recommendations, recommendation_bullet, recommendation_table
from .recommend import LATENCY_ONLY_LABEL, Candidate, Recommendation, recommend
from .summary import int8_summary, pytorch_advice
from .training import training_section
from .formatting import fmt_ms
from .tables import (PUBLISHED_LABEL, arch_tables, flagged_records, host_table, published_table, ranking_tables,
                     retention_tables, scaling_table, warnings_table, warnings_of)
from .variants import MeasuredVariant, collect_variants, index

DEFAULT_RESULTS = "reports/latest-bench.json"


def default_name(merged: dict, today: date | None = None) -> str:
    presets = sorted({str(r.get("preset")) for r in merged["results"] if r.get("preset")}) or ["report"]
    return f"{'+'.join(presets)}-{(today or date.today()).isoformat()}"


def _check_name(name: str) -> str:
    if not name or name in (".", "..") or "/" in name or os.sep in name or name.startswith("."):
        raise BadInput(f"report name {name!r} must be a plain folder name (no '/', not starting with '.')")
    return name


def weights_banner(variants: list[MeasuredVariant], random_init: set[str]) -> Banner | None:
    """The red banner: which presets (and architectures) have random-init weights, and which are
    trained, so a reader of a mixed results file knows which accuracy figures mean something."""
    if not random_init:
        return None
    by_preset: dict[str, list[str]] = {}
    for key in sorted(random_init):
        preset, _, arch = key.partition("/")
        by_preset.setdefault(preset, []).append(arch)
    parts = []
    for preset, archs in by_preset.items():
        n_all = len({v.arch for v in variants if v.preset == preset})
        parts.append(f"preset {preset} (" + ("every architecture: " if len(archs) >= n_all > 1 else "")
                     + ", ".join(archs) + ")")
    presets = sorted({v.preset for v in variants})
    trained = [p for p in presets if p not in by_preset and all(v.weights == "trained" for v in variants
                                                                if v.preset == p)]
    unknown = [p for p in presets if p not in by_preset and p not in trained]
    text = (f"RANDOM-INIT WEIGHTS in {'; '.join(parts)}: exported or benchmarked with random, untrained weights. "
            "Their latencies, sizes and MAC shares are real; their accuracy cannot be judged, their tables show "
            "agreement with fp32 only, and their recommendations are on latency only.")
    if trained:
        text += (f" Trained weights: preset {', '.join(trained)} — its accuracy, retention verdicts and "
                 "recommendations are real.")
    if unknown:
        text += f" Weights not recorded: preset {', '.join(unknown)}."
    if not trained and not unknown:
        text += " No preset in this report has trained weights."
    return Banner("danger", text)


def assemble(merged: dict, manifests: dict, variants: list[MeasuredVariant], recs: list[Recommendation],
             plots: list[tuple[str, str]], *, name: str, random_init: set[str], profile_notes: list[str],
             summaries: tuple | None = None, host_warnings: list[str] = ()) -> ReportDoc:
    """The report document. ``summaries``: ``(int8_summary(...), pytorch_advice(...))`` when the
    caller computed them already (their data also goes to results.json)."""
    hosts = merged["hosts"]
    presets = sorted({v.preset for v in variants})
    archs = []
    for v in variants:
        if v.arch not in archs:
            archs.append(v.arch)
    idx = index(variants)
    on = "; ".join(hosts) if len(hosts) == 1 else f"{len(hosts)} hosts: {'; '.join(hosts)}"   # CPU (class, cores)
    doc = ReportDoc(title=f"drift-edge deployment report: {name}",
                    subtitle=(f"preset {', '.join(presets)}; {len(merged['results'])} measurements on {on}; "
                              f"{len(manifests)} export manifest(s); generated {merged['created']}"))
    wb = weights_banner(variants, random_init)
    if wb:
        doc.banners.append(wb)
    for w in host_warnings:
        doc.banners.append(Banner("warning", w))
    stale = stale_measurements(merged, manifests)
    if stale:
        doc.banners.append(Banner("danger", (
            f"{len(stale)} variant(s) were measured on files their export no longer holds (the sha256 in the "
            "results differs from the manifest's; the export changed after the bench): " + ", ".join(stale[:6])
            + (" ..." if len(stale) > 6 else "") + ". Their latencies describe other files: re-run the bench.")))
    flagged = flagged_records(merged)
    if flagged:
        doc.banners.append(Banner("warning", (
            f"{len(flagged)} of {len(merged['results'])} measurements are flagged noisy or oversubscribed (marked '~'); "
            "treat them as rough.")))
    if not manifests:
        doc.banners.append(Banner("warning", "No export manifests were found: status, size, int8 MAC share and "
                                             "accuracy come from the bench results alone."))
    failed = [v for v in variants if v.status not in ("ok", "inconclusive", "skipped")]
    skipped = [v for v in variants if v.status == "skipped"]
    for line in skipped_lines((v.preset, v.arch, v.runtime, v.precision, v.error) for v in skipped):
        doc.banners.append(Banner("info", f"{line}. Skipped, not failed: the host that exported them cannot "
                                          "build or run them."))
    if failed:
        doc.banners.append(Banner("warning", f"{len(failed)} variant(s) failed: " + ", ".join(
            f"{v.arch} {v.label} ({v.status})" for v in failed[:8]) + (" ..." if len(failed) > 8 else "")))
    inconclusive = [v for v in variants if v.status == "inconclusive"]
    if inconclusive:
        doc.banners.append(Banner("warning", (
            f"{len(inconclusive)} variant(s) inconclusive (accuracy drop beyond the export tolerance, but not "
            "significantly on its held-out set; shown, never recommended): " + ", ".join(
                f"{v.arch} {v.label}" + (f" (n ≈ {acc.n_to_decide(v):,} would decide)" if acc.n_to_decide(v) else "")
                for v in inconclusive[:6]) + (" ..." if len(inconclusive) > 6 else ""))))
    warns = [(v, w) for v in variants for w in warnings_of(v)]
    if warns:
        doc.banners.append(Banner("warning", f"{len(warns)} deployment warning(s) (float convolutions left by ONNX "
                                             "Runtime, execution precision other than the label, pt2 thread "
                                             "mismatch): see Results per architecture."))

    (int8_sec, _), (pt_sec, _) = summaries or (int8_summary(variants), pytorch_advice(variants))
    doc.sections.append(int8_sec)

    summary = Section("Recommendation", anchor="recommendation")
    if recs:
        for r in recs:
            summary.bullets.append(recommendation_bullet(r, idx))
        summary.tables.append(recommendation_table(recs, variants))
    else:
        summary.paragraphs.append("No profile was given (pass --profiles ci,...): no recommendation was made. "
                                  "The fastest measured variant per host is listed below.")
        for h in hosts:
            best = _fastest(variants, h)
            if best:
                summary.bullets.append(f"{h}: fastest measured is {best[0]} at p50 {fmt_ms(best[1])} ms")
    if any(r.latency_only for r in recs) or (not recs and random_init):
        summary.paragraphs.insert(0, f"Labelled: {LATENCY_ONLY_LABEL} (presets with random-init weights).")
    summary.paragraphs.append("Only a variant whose status is ok is recommended: an inconclusive accuracy "
                              "(a drop beyond the export tolerance that its held-out samples cannot establish) or a "
                              "failed one is shown in the tables, never chosen; oversubscribed thread counts are "
                              "never chosen either.")
    summary.paragraphs += profile_notes
    doc.sections.append(summary)
    doc.sections.append(pt_sec)

    ret = Section("Accuracy retention", anchor="retention", tables=retention_tables(variants))
    ret.paragraphs.append("Every bf16 and int8 variant against the fp32 PyTorch model on the same held-out samples "
                          "of its export: accuracy with its 95 % Wilson interval, the paired drop with its 95 % "
                          "interval, the discordant counts and exact McNemar p, top-1 agreement, KL divergence and "
                          "logit cosine, and the tolerance verdict.")
    if not ret.tables:
        ret.paragraphs.append("No bf16 or int8 variant was exported or benchmarked.")
    doc.sections.append(ret)
    trained = training_section(manifests)
    if trained is not None:
        doc.sections.append(trained)

    rank = Section("All runtimes ranked", anchor="ranking", tables=ranking_tables(variants))
    rank.paragraphs.append("Every variant of every runtime at each thread count, fastest first, with what it keeps of "
                           "the fp32 model's accuracy. Variants whose status is not ok (inconclusive, failed "
                           "tolerance) are listed (their latency is real) but never recommended. A latency measured off its "
                           "runtime's target CPU (ExecuTorch + XNNPACK on x86: not the Arm target) follows the "
                           "ranked ones, unranked (#: —).")
    doc.sections.append(rank)
    wt = warnings_table(variants)
    res = Section("Results per architecture", anchor="results", tables=([wt] if wt else []) + arch_tables(variants))
    res.paragraphs.append("Status: ok, inconclusive (int8/bf16 accuracy drop beyond the export tolerance, not "
                          "significantly), failed validation (fp32 parity against eager PyTorch), failed tolerance "
                          "(a significant accuracy loss beyond the tolerance) or failed. int8 MACs: the share of the "
                          "model's multiply-adds that really run in int8. Executes: the precision the runtime reports "
                          "it runs (OpenVINO runs bf16 by default on AMX/AVX512-BF16 hosts: that is bf16, not fp32).")
    doc.sections.append(res)
    scaling = scaling_table(variants)
    if scaling is not None:
        doc.sections.append(Section("Thread scaling", anchor="scaling", tables=[scaling]))
    doc.sections.append(Section("Plots", anchor="plots", images=[Image(f, c) for f, c in plots]))
    doc.sections.append(Section("Paper figures", anchor="published",
                                paragraphs=[f"Figures from the DRIFT paper ({PUBLISHED_LABEL})."],
                                tables=[published_table(manifests, archs)]))

    trust = Section("Host and trust", anchor="trust", tables=[host_table(hosts)])
    for s in merged["sources"]:
        st = s.get("settings") or {}
        st_s = ", ".join(f"{k}={st[k]}" for k in ("mode", "rounds", "batch", "threads") if k in st)
        trust.bullets.append(f"{s['path']}: {s['n_results']} results from {s['host']}" + (f" ({st_s})" if st_s else ""))
    if merged.get("superseded"):
        trust.bullets.append(f"{merged['superseded']} measurement(s) repeated on the same host were replaced by the "
                             "later file's copy.")
    for r in flagged:
        why = [w for w in ("noisy", "oversubscribed") if r.get(w)]
        trust.bullets.append(f"flagged {'+'.join(why)}: {r['host']} {r['arch']} {variant_label(r['runtime'], r['precision'])} "
                             f"@{r['threads']}t (cv {r.get('cv', float('nan')):.2f}, n={r.get('n_runs')})")
    if not flagged:
        trust.bullets.append("no measurement is flagged noisy or oversubscribed")
    w = weights_of(merged, manifests)
    trust.bullets.append("weights: " + "; ".join(f"{k}: {', '.join(sorted(v))}" for k, v in sorted(w.items())))
    doc.sections.append(trust)
    return doc


def _fastest(variants, host):
    best = None
    for v in variants:
        if v.host == host and v.status == "ok" and not v.latency_note:   # off-target: never the fastest
            b = v.best()
            if b and (best is None or b[1]["p50_ms"] < best[1]):
                best = (f"{v.arch} {v.label} @{b[0]}t", b[1]["p50_ms"])
    return best


def random_init_set(merged: dict, manifests: dict, variants: list[MeasuredVariant]) -> set[str]:
    s = set(weights_of(merged, manifests).get("random-init", set()))
    s |= {f"{v.preset}/{v.arch}" for v in variants if v.weights == "random-init"}
    return s


def build_report(results_paths, exports_dir, out_dir, name=None, profiles=None, robustness=None, *,
                 force: bool = False, profile_results=None, crosscheck=None) -> Path:
    """Merge bench result file(s) with the export manifests under ``exports_dir`` (``None``: no
    manifests) and write ``<out_dir>/<name>/`` atomically: report.md, index.html, results.json and
    the PNG plots. ``profiles``: names or paths read by ``drift_edge.profiles``, or
    :class:`Constraint` objects / dicts with ``latency_budget_ms`` and ``accuracy_tolerance_pts``;
    ``None`` makes no recommendation. ``robustness``: a ``drift-edge robustness`` JSON, included
    when it is for a benchmarked preset. ``profile_results``: a ``drift-edge profile`` JSON, the
    section "Why int8 buys N x here" when it is for a benchmarked preset. ``crosscheck``: a
    ``drift-edge-deploy crosscheck`` JSON, its rows of the benchmarked presets in "On the Arm
    target" (drift_edge.report.target). An existing ``<out_dir>/<name>/`` is replaced only when
    drift-edge wrote it (``drift_edge.fileio.check_output_dir``) or ``force``; a file there is
    never deleted. Returns the report folder."""
    if isinstance(results_paths, (str, os.PathLike)):
        results_paths = [results_paths]
    paths = [Path(p) for p in results_paths]
    if not paths:
        raise BadInput("no bench results given")
    docs = [(str(p), load_results_file(p)) for p in paths]
    merged = merge_results(docs)
    manifests = load_manifests(exports_dir)
    # only the manifests of the presets that were benchmarked: an export root usually holds
    # several presets, and an unbenchmarked one would only add empty rows
    benched = {r.get("preset") for r in merged.get("results", []) if r.get("preset")}
    if benched:
        manifests = {k: m for k, m in manifests.items() if m.get("preset") in benched}
    variants = collect_variants(merged, manifests)
    if not variants:
        raise BadInput("the bench results hold no measurement to report")
    name = _check_name(name or default_name(merged))
    final = check_output_dir(Path(out_dir) / name, force=force, flag="--out/--name")
    ri = random_init_set(merged, manifests, variants)
    presets = sorted({v.preset for v in variants})
    constraints, notes = resolve_profiles(profiles, presets=presets)
    rob = load_robustness(robustness, presets) if robustness else None    # validated before any work
    prof = load_profile_results(profile_results, presets) if profile_results else None
    xc = load_crosscheck(crosscheck, presets) if crosscheck else None
    accuracy_notes = apply_measured(variants, rob)   # before any recommendation: the run's measurement, not the claim
    line = source_line(variants)
    notes = notes + ([line] if line else [])
    recs = make_recommendations(variants, merged, constraints, random_init=ri)
    summaries = (int8_summary(variants), pytorch_advice(variants))

    made, stage = missing_parents(final), None    # a report that fails leaves no folder it made
    try:
        stage = staging_dir(final, kind="report")
        plots = make_plots(variants, stage, random_init=False)   # per panel, from each preset's weights
        doc = assemble(merged, manifests, variants, recs, plots, name=name, random_init=ri, profile_notes=notes,
                       summaries=summaries, host_warnings=host_class_warnings(constraints, merged["hosts"]) + accuracy_notes)
        if rob is not None:
            doc.sections.insert(len(doc.sections) - 1, robustness_section(rob, str(robustness)))
        arm = arm_target_section(manifests, variants, exports_dir, xc, str(crosscheck) if xc else None)
        if arm is not None:
            doc.sections.insert(len(doc.sections) - 1, arm)
        if prof is not None:
            why = why_int8_section(prof, str(profile_results), stage)
            doc.sections.insert(len(doc.sections) - 1, why)
            plots = plots + [(i.file, i.caption) for i in why.images]
        out = dict(merged)
        out["report"] = {"name": name, "random_init": sorted(ri), "plots": [f for f, _ in plots]}
        if prof is not None:
            out["why_int8"] = {"source": str(profile_results), "host": prof.get("host"),
                               "comparisons": prof["comparisons"]}
        if xc is not None:
            out["crosscheck"] = {"source": str(crosscheck), "host": xc["host"], "reference": xc["reference"],
                                 "passed": xc["passed"], "failures": xc["failures"], "rows": xc["rows"]}
        out["manifests"] = {k: {kk: vv for kk, vv in m.items() if kk != "_dir"} for k, m in manifests.items()}
        out["recommendations"] = [r.to_dict() for r in recs]
        out["int8_summary"] = summaries[0][1]
        out["pytorch_artifact"] = summaries[1][1]
        atomic_write_json(stage / "results.json", out)
        atomic_write_text(stage / "report.md", render_markdown(doc))
        atomic_write_text(stage / "index.html", render_html(doc, stage))
        publish(stage, tree=True)
        replace_dir(stage, final, force=force, flag="--out/--name")
    except BaseException as e:
        import shutil
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
        remove_empty_dirs(made)
        se = storage_error(e)
        if se is not None and not isinstance(e, StorageError):   # a full disk: name the report's file, not the stage's
            raise StorageError(storage_message(se, final, stage)) from e
        raise
    return final


__all__ = ["DEFAULT_RESULTS", "Candidate", "Constraint", "Recommendation", "build_report", "collect_variants",
           "default_name", "load_manifests", "load_results_file", "merge_results", "recommend"]
