"""The report says which recipe made each checkpoint and whether training had reached its plateau."""
from __future__ import annotations

from drift_edge.train import training_summary
from drift_edge.report.training import training_section


def _manifest(history, recipe_name="plateau", weights="trained"):
    ti = {"recipe": {"name": recipe_name, "optimizer": "adamw", "lr": 1e-3, "schedule": "cosine",
                     "early_stopping": True, "monitor": "accuracy", "patience": 5, "min_epochs": 10, "epochs": 12},
          "recipe_name": recipe_name, "epochs_run": len(history), "epochs_max": 12, "stop_reason": "epoch budget",
          "best_epoch": 11, "n_train": 384, "n_val": 96, "history": [{"val_accuracy": a} for a in history]}
    return {"weights": weights, "checkpoint": {"training": training_summary(ti)},
            "eval": {"accuracy": 0.775, "n_samples": 2016}}


def test_rows_name_the_recipe_and_judge_the_plateau():
    flat = [0.5, 0.6, 0.71, 0.71, 0.7, 0.71, 0.71, 0.71]
    rising = [0.5, 0.55, 0.6, 0.62, 0.65, 0.68, 0.7, 0.72]
    sec = training_section({"edge/drift": _manifest(flat), "edge/raw-only": _manifest(rising, "paper"),
                            "edge/x": _manifest(flat, weights="random-init")})
    rows = {r[0]: r for r in sec.tables[0].rows}
    assert set(rows) == {"edge/drift", "edge/raw-only"}                   # random-init has no training to show
    assert rows["edge/drift"][1] == "plateau" and "plateau" in rows["edge/drift"][6]
    assert "+0.0 pts" in rows["edge/drift"][6]
    assert rows["edge/raw-only"][1] == "paper" and "no plateau" in rows["edge/raw-only"][6]
    assert "one val sample = 1.0 pts" in rows["edge/raw-only"][6]
    assert "patience 5 on val accuracy" in rows["edge/drift"][2] and "n = 2016" in rows["edge/drift"][8]


def test_no_section_without_training_records():
    assert training_section({"tiny/drift": {"weights": "trained", "checkpoint": {}}}) is None
    assert training_summary(None) is None
