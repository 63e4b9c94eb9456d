"""Sections for studies run beside the benchmark: robustness (``drift-edge robustness``)."""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import BadInput
from .document import Section
from .tables import Table


def load_robustness(path, presets: list[str]) -> dict | None:
    """The robustness JSON at ``path`` when it is for one of ``presets``; None otherwise."""
    p = Path(path)
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise BadInput(f"robustness results {p} are unreadable ({type(e).__name__}); re-run drift-edge robustness") from None
    if not isinstance(doc, dict) or "results" not in doc or "retention" not in doc:
        raise BadInput(f"robustness results {p} lack results/retention; re-run drift-edge robustness")
    return doc if doc.get("preset") in presets else None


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
    ret = [[r["arch"], r["runtime"], r["precision"], f"{r['mean_accuracy_ratio']:.3f}",
            f"{r['min_accuracy_ratio']:.3f}", str(r.get("worst_perturbation", "—"))] for r in doc["retention"]]
    if ret:
        sec.tables.append(Table("int8 robustness retention against fp32",
                                ["arch", "runtime", "precision", "mean acc. ratio", "min acc. ratio",
                                 "worst perturbation"], ret))
    return sec
