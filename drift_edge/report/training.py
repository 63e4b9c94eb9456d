"""How each trained checkpoint of the report was made: the recipe, where training stopped and
whether it had reached its plateau (from the export manifests' ``checkpoint.training``)."""
from __future__ import annotations

from .document import Markup
from .document import Section
from .document import Table

#: the last five epochs raising the best validation accuracy by less than this (points) is a plateau
PLATEAU_PTS = 0.5


def _pct(v) -> str:
    return f"{100 * v:.1f} %" if isinstance(v, (int, float)) and not isinstance(v, bool) else "—"


def _plateau(gain, n_val) -> str:
    if not isinstance(gain, (int, float)) or isinstance(gain, bool):
        return "— (fewer than 6 epochs)"
    one = f"; one val sample = {100 / n_val:.1f} pts" if isinstance(n_val, int) and n_val > 0 else ""
    return f"+{gain:.1f} pts: {'plateau' if gain < PLATEAU_PTS else 'no plateau'}{one}"


def training_section(manifests: dict) -> Section | None:
    """One row per trained export that records its training; None when none does."""
    rows = []
    for key in sorted(manifests):
        m = manifests[key] or {}
        tr = (m.get("checkpoint") or {}).get("training")
        if m.get("weights") != "trained" or not isinstance(tr, dict):
            continue
        r = tr.get("recipe") if isinstance(tr.get("recipe"), dict) else {}
        how = ", ".join(str(x) for x in (r.get("optimizer"), f"lr {r.get('lr'):g}" if isinstance(r.get("lr"), float)
                                         else None, r.get("schedule"),
                                         f"patience {r.get('patience')} on val {r.get('monitor', 'loss')}"
                                         if r.get("early_stopping") else "fixed epochs",
                                         f"min {r['min_epochs']} epochs" if r.get("min_epochs") else None) if x)
        acc = (m.get("eval") or {}).get("accuracy")
        rows.append([key, str(tr.get("recipe_name") or "paper"), how,
                     f"{tr.get('epochs_run')} of {tr.get('epochs_max')}", str(tr.get("stop_reason") or "—"),
                     f"{_pct(tr.get('best_val_accuracy'))} (epoch {tr.get('best_epoch') or '—'})",
                     _plateau(tr.get("plateau_gain_last5_pts"), tr.get("n_val")),
                     f"{tr.get('n_train')} / {tr.get('n_val')}" + (f" ({tr['val_side']})" if tr.get("val_side") else ""),
                     f"{_pct(acc)} (n = {(m.get('eval') or {}).get('n_samples')})"])
    if not rows:
        return None
    sec = Section("How the models were trained", anchor="training", tables=[Table(
        "Checkpoints", ["preset/arch", "recipe", "settings", "epochs", "stopped by", "best val accuracy",
                        "last 5 epochs", "train / val samples", "held-out accuracy (eager fp32)"], rows)])
    sec.paragraphs.append(Markup(
        "The recipe of each checkpoint (`--recipe`: `paper` reproduces the paper's, `plateau` trains until "
        "validation accuracy stops improving). \"Last 5 epochs\" is how much they still raised the best "
        f"validation accuracy: under {PLATEAU_PTS} points the model had reached its plateau, so its accuracy "
        "is not an artefact of where training stopped; a validation side of its own sessions (edge) is generated "
        "apart from the training side, as the held-out side is. The held-out accuracy is the export's, on the samples "
        "every variant's retention is measured on."))
    return sec
