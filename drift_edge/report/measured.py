"""Accuracy the report judges by: measured in this run where it was, the manifest's claim only
where nothing measured it, and never a claim that a measurement contradicts.

A manifest's accuracy figures (``retention`` of each record) are written by the export, but a
manifest is a file anyone who can write the folder can edit, and an artifact can be replaced and
re-hashed under an old claim. Where the run measured the deployed variants' predictions on clean
held-out inputs (the robustness stage, ``drift-edge robustness``: the deploy session of each
variant, the same inputs for all), :func:`apply_measured` makes that measurement the variant's
accuracy in every table, plot and recommendation:

- a reduced precision (bf16, int8) gets its drop from the **paired table against the fp32
  artifact of its runtime** on those inputs (``paired_fp32``), with the paired 95 % interval and the
  exact McNemar p, judged at the export's tolerance (:func:`drift_edge.retention.verdict`): a
  variant whose measured drop fails the tolerance is ``failed-tolerance`` (never recommended),
  whatever the manifest says;
- any variant whose claimed accuracy lies outside the 99.9 % Wilson interval of its measured
  accuracy is ``contradicted`` (never recommended), with both numbers in its note.

Where no measurement exists (a report without ``--robustness``), the claim stays and is labelled
a claim (:data:`CLAIMED`).
"""
from __future__ import annotations

from ..retention import mcnemar_exact, paired_difference_ci, verdict, wilson_interval
from .document import Markup

MEASURED = "measured in this run (deploy session, clean held-out inputs)"
CLAIMED = "claimed by the export manifest (not re-measured)"
CONTRADICTED = "contradicted"
#: a claim outside this interval of the measured accuracy is not sampling noise
CONTRADICTION_CONFIDENCE = 0.999
REDUCED = ("bf16", "int8-dynamic", "int8-static")


def clean_rows(robustness: dict | None, preset: str) -> dict[tuple[str, str, str], dict]:
    """``{(arch, runtime, precision): row}`` of the robustness doc's clean (unperturbed) rows: the
    perturbation named ``clean`` of kind ``none`` (drift_edge.perturb.standard_suite); a document
    without one measured nothing this module can use, and gives ``{}``."""
    if not robustness or robustness.get("preset") != preset or robustness.get("weights") != "trained":
        return {}
    return {(r["arch"], r["runtime"], r["precision"]): r for r in robustness.get("results", [])
            if r.get("perturbation") == "clean" and r.get("kind", "none") == "none"}


def _measured_retention(cells: dict, claimed: dict | None) -> dict:
    n11, b, c, n00 = (cells[k] for k in ("both_right", "b", "c", "both_wrong"))
    n = n11 + b + c + n00
    lo, hi = paired_difference_ci(n11, b, c, n00, 0.95)
    out = {"both_right": n11, "b": b, "c": c, "both_wrong": n00, "n": n,
           "accuracy": (n11 + c) / n, "reference_accuracy": (n11 + b) / n,
           "drop_pts": 100.0 * (b - c) / n, "drop_ci_pts": [100.0 * lo, 100.0 * hi],
           "mcnemar_p": mcnemar_exact(b, c), "reference": "fp32 artifact of the same runtime",
           "source": MEASURED}
    tol = (claimed or {}).get("tolerance_pts")
    if isinstance(tol, (int, float)) and not isinstance(tol, bool):
        out["tolerance_pts"] = float(tol)
        out["verdict"] = verdict(n11, b, c, n00, tolerance=float(tol) / 100.0)
    return out


def apply_measured(variants, robustness: dict | None) -> list[str]:
    """Replace claimed accuracy with what the robustness stage measured (module docstring), in
    place; one line per variant whose claim the measurement contradicts or whose measured drop
    fails its tolerance."""
    notes = []
    rows_by_preset: dict[str, dict] = {}
    for v in variants:
        if v.reference or v.weights == "random-init":
            continue
        if v.preset not in rows_by_preset:        # once per preset, not once per variant
            rows_by_preset[v.preset] = clean_rows(robustness, v.preset)
        rows = rows_by_preset[v.preset]
        row = rows.get((v.arch, v.runtime, v.precision))
        if row is None:
            v.accuracy_source = CLAIMED if v.accuracy is not None or v.retention else None
            continue
        claimed_acc = v.accuracy
        n, measured_acc = int(row["n_samples"]), float(row["accuracy"])
        v.accuracy_source = MEASURED
        if v.precision in REDUCED and isinstance(row.get("paired_fp32"), dict):
            ret = _measured_retention(row["paired_fp32"], v.retention)
            v.retention = ret
            v.accuracy, v.accuracy_delta = ret["accuracy"], -ret["drop_pts"] / 100.0
            if ret.get("verdict") == "failed-tolerance" and v.status == "ok":
                v.status, v.error = "failed-tolerance", (
                    f"measured in this run: drop {ret['drop_pts']:.2f} pts [{ret['drop_ci_pts'][0]:.2f}, "
                    f"{ret['drop_ci_pts'][1]:.2f}] against {v.runtime} fp32 on {n} held-out samples, beyond its "
                    f"{ret['tolerance_pts']:g} pts tolerance")
                notes.append(f"{v.preset}/{v.arch} {v.runtime}:{v.precision}: {v.error}")
        else:
            v.accuracy = measured_acc
        if claimed_acc is not None and n > 0:
            lo, hi = wilson_interval(round(measured_acc * n), n, CONTRADICTION_CONFIDENCE)
            if not lo <= claimed_acc <= hi:
                v.status = CONTRADICTED
                v.error = (f"the export claims {100 * claimed_acc:.2f} % accuracy; this run measured "
                           f"{100 * measured_acc:.2f} % [{100 * lo:.2f}, {100 * hi:.2f}] on {n} held-out samples "
                           "(the artifact is not what its manifest describes: export it again)")
                notes.append(f"{v.preset}/{v.arch} {v.runtime}:{v.precision}: {v.error}")
    return notes


def source_line(variants) -> str | None:
    """One sentence for the summary: how many variants' accuracy was measured in this run and how
    many keep their manifest's claim; None where no variant has an accuracy figure."""
    measured = sum(1 for v in variants if v.accuracy_source == MEASURED)
    claimed = sum(1 for v in variants if v.accuracy_source == CLAIMED)
    if not measured and not claimed:
        return None
    parts = []
    if measured:
        parts.append(f"{measured} variant(s) {MEASURED}, judged on those predictions (a reduced precision on "
                     "its paired table against its runtime's fp32)")
    if claimed:
        parts.append(f"{claimed} variant(s) {CLAIMED}; give `--robustness` with a `drift-edge robustness` JSON "
                     "of these exports to judge them on measured predictions")
    return Markup("Accuracy: " + "; ".join(parts) + ".")      # counts and labels only: no value to escape
