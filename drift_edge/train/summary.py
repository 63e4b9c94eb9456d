"""How a checkpoint was trained, as reports show it, read from its ``train_info``."""
from __future__ import annotations


def plateau_gain(history: list[dict], last: int = 5) -> float | None:
    """How much the last ``last`` epochs raised the best validation accuracy, in points (0.0: not
    at all, the run had reached its plateau); None with fewer than ``last + 1`` epochs."""
    acc = [h.get("val_accuracy") for h in history or []]
    if len(acc) <= last or not all(isinstance(a, (int, float)) for a in acc):
        return None
    return round(100.0 * max(0.0, max(acc[-last:]) - max(acc[:-last])), 4)


def recipe_name_of(train_info: dict | None) -> str:
    """The named recipe a checkpoint's ``train_info`` was trained with (``paper`` for checkpoints
    written before recipes had names)."""
    ti = train_info if isinstance(train_info, dict) else {}
    recipe = ti.get("recipe") if isinstance(ti.get("recipe"), dict) else {}
    return ti.get("recipe_name") or recipe.get("name") or "paper"


def training_summary(train_info: dict | None) -> dict | None:
    """How the checkpoint was trained, as the report shows it: the recipe (its name and
    settings), epochs run of the budget and why it stopped, the best validation accuracy and its
    epoch, and how much the last five epochs still raised it (points; 0.0 means a plateau)."""
    ti = train_info if isinstance(train_info, dict) else {}
    if not ti:
        return None
    hist = [h for h in ti.get("history") or [] if isinstance(h, dict)]
    accs = [h.get("val_accuracy") for h in hist if isinstance(h.get("val_accuracy"), (int, float))]
    recipe = ti.get("recipe") if isinstance(ti.get("recipe"), dict) else {}
    return {"recipe_name": recipe_name_of(ti),
            "recipe": {k: recipe.get(k) for k in ("optimizer", "lr", "schedule", "early_stopping", "monitor",
                                                   "patience", "min_epochs", "epochs", "batch_size")
                       if k in recipe},
            "epochs_run": ti.get("epochs_run"), "epochs_max": ti.get("epochs_max"),
            "stop_reason": ti.get("stop_reason"), "best_epoch": ti.get("best_epoch"),
            "best_val_accuracy": max(accs) if accs else None,
            "plateau_gain_last5_pts": plateau_gain(hist), "n_train": ti.get("n_train"), "n_val": ti.get("n_val"),
            "seconds_per_epoch": ti.get("seconds_per_epoch"), "val_accuracy_history": accs,
            "val_side": ("own sessions" if isinstance(ti.get("data_spec"), dict) and ti["data_spec"].get("n_val")
                         else "carved from training")}
