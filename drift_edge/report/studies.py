"""Sections for studies run beside the benchmark: robustness (``drift-edge robustness``)."""
from __future__ import annotations

from pathlib import Path

from ..errors import BadInput
from .document import Section
from .document import Table


def load_study(path, what: str, validate, command: str) -> dict | None:
    """The JSON document of a study at ``path`` (``what``: how errors name it), checked by
    ``validate(doc) -> list of problems``; None when ``path`` does not exist (a default input is
    optional); BadInput naming the first problem and the ``command`` that writes it otherwise."""
    p = Path(path)
    if not p.exists():
        return None
    if not p.is_file():
        raise BadInput(f"{what} {p} is not a regular file; give the JSON {command} wrote")
    from ..fileio import read_json_file
    doc = read_json_file(p, what)
    errs = validate(doc)
    if errs:
        raise BadInput(f"{what} {p}: {errs[0]}" + (f" (+{len(errs) - 1} more)" if len(errs) > 1 else "")
                       + f"; re-run {command}")
    return doc


def load_robustness(path, presets: list[str]) -> dict | None:
    """The robustness JSON at ``path`` when it is for one of ``presets``; None otherwise."""
    from ..robustness import validate_robustness
    doc = load_study(path, "robustness results", validate_robustness, "drift-edge robustness")
    return doc if doc is not None and doc.get("preset") in presets else None


def robustness_section(doc: dict, source: str) -> Section:
    """Accuracy per perturbation and variant, and int8 retention against fp32."""
    sec = Section("Robustness", anchor="robustness")
    n = doc["results"][0]["n_samples"] if doc["results"] else 0
    sec.paragraphs.append(
        f"From {source} (preset {doc.get('preset')}, data {doc.get('data')}, weights {doc.get('weights')}): "
        f"accuracy on {n} held-out samples under controlled perturbations, the same perturbed inputs for "
        "every variant. Retention = int8 accuracy / fp32 accuracy of the same runtime under the same perturbation.")
    if doc.get("weights") != "trained" or doc.get("accuracy_meaningful") is False:
        sec.paragraphs.append("RANDOM-INIT WEIGHTS in this study: its accuracies mean nothing.")
    by_arch: dict[str, dict] = {}
    for r in doc["results"]:
        by_arch.setdefault(r["arch"], {}).setdefault(r["perturbation"], {})[f"{r['runtime']} {r['precision']}"] = r
    for arch, rows in by_arch.items():
        cols = list(dict.fromkeys(k for v in rows.values() for k in v))
        body = [[p] + [f"{rows[p][c]['accuracy'] * 100:.1f}" if c in rows[p] else "—" for c in cols]
                for p in doc.get("perturbations") or rows]
        sec.tables.append(Table(f"{arch}: accuracy (%) under perturbation", ["perturbation"] + cols, body))
    def ratio(v):
        return "—" if v is None else f"{v:.3f}"
    ret = [[r["arch"], r["runtime"], r["precision"], ratio(r.get("mean_accuracy_ratio")),
            ratio(r.get("min_accuracy_ratio")), str(r.get("worst_perturbation") or "—")] for r in doc["retention"]]
    if ret:
        sec.tables.append(Table("int8 robustness retention against fp32",
                                ["arch", "runtime", "precision", "mean acc. ratio", "min acc. ratio",
                                 "worst perturbation"], ret))
    return sec
