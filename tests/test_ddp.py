"""The unchanged train command under torchrun: 2 processes, DistributedDataParallel on gloo."""
import json
import os
import subprocess
import sys

import pytest

from drift_edge.checkpoint import load_checkpoint


@pytest.mark.slow
def test_train_under_torchrun_two_processes(tmp_path):
    out, js = tmp_path / "ck", tmp_path / "ddp.json"
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "drift_edge.cli", "train", "--preset", "tiny", "--arch", "drift", "--seeds", "42",
           "--epochs", "1", "--n-samples", "96", "--out", str(out), "--json", str(js)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    assert p.stdout.count("published: paper Table I") == 1       # only rank 0 prints the table
    res = json.loads(js.read_text())
    assert res["world_size"] == 2 and res["results"][0]["arch"] == "drift"
    assert p.stderr.count("[drift seed 42] epoch 1/1") == 1       # epoch lines from rank 0 only
    _, meta = load_checkpoint(out / "tiny" / "drift.safetensors")
    assert meta["train_info"]["world_size"] == 2 and meta["train_info"]["epochs_run"] == 1
    assert sorted(f.name for f in (out / "tiny").iterdir()) == ["drift.safetensors", "drift.seed42.safetensors"]
