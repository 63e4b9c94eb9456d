"""A model's predictions and metrics on in-memory arrays (validation each epoch, the held-out
side after training)."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


@torch.no_grad()
def predict_logits(model, x: np.ndarray, batch_size: int = 64) -> np.ndarray:
    was = model.training
    model.eval()
    out = [model(torch.from_numpy(np.ascontiguousarray(x[i:i + batch_size]))).float().numpy()
           for i in range(0, len(x), batch_size)]
    model.train(was)
    return np.concatenate(out) if out else np.zeros((0, model.config.num_classes), np.float32)


def evaluate_arrays(model, x: np.ndarray, y: np.ndarray) -> dict:
    from ..metrics import accuracy, confusion_matrix, macro_f1
    logits = predict_logits(model, x)
    pred = logits.argmax(1)
    c = model.config.num_classes
    loss = float(F.cross_entropy(torch.from_numpy(logits), torch.from_numpy(y)).item()) if len(y) else float("nan")
    return {"accuracy": accuracy(y, pred), "f1": macro_f1(y, pred, c), "loss": loss,
            "confusion_matrix": confusion_matrix(y, pred, c).tolist(), "n_samples": int(len(y))}
