"""Export: round trip of every architecture in both formats, embedded metadata, BN folding,
validation failures, atomic re-export, CLI exit codes (tiny preset)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from drift_edge import cli
from drift_edge.checkpoint import load_checkpoint
from drift_edge.backends.onnxruntime.export import fold_batchnorm
from drift_edge.export import export_arch, validate_artifact
from drift_edge.backends.onnxruntime import export as onnx_export
from drift_edge import parity
from drift_edge.fileio import sha256_file
from drift_edge.models import create_model, list_models

ARCHS = list_models()


@pytest.fixture(scope="module")
def exported(tiny_exports):
    """The session's random-init tiny exports (fp32 + int8-static); read-only."""
    manifests = {a: json.loads((tiny_exports / "tiny" / a / "manifest.json").read_text()) for a in ARCHS}
    return tiny_exports, manifests


def _dir(exported, arch):
    return exported[0] / "tiny" / arch


def _inputs(n=5, seed=3):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 0.8, size=(n, 6, 32, 32)).astype(np.float32)
    x[0] = 0.0          # dark pixel frame: every ratio denominator is eps
    x[1, 2] = 0.0       # one black band
    return x


@pytest.mark.parametrize("arch", ARCHS)
def test_roundtrip_both_formats(exported, arch):
    import onnxruntime as ort

    d = _dir(exported, arch)
    man = json.loads((d / "manifest.json").read_text())
    got = [(a["path"], a["runtime"], a["precision"], a["status"]) for a in man["artifacts"]]
    assert got[:2] == [("model.ts", "torchscript", "fp32", "ok"), ("model.onnx", "onnxruntime", "fp32", "ok")]
    # OpenVINO IR converted from the validated ONNX; bf16 compiles the same IR, skipped where the host has none
    assert [g[:3] for g in got[2:4]] == [("model.xml", "openvino", "fp32"), ("model.xml", "openvino", "bf16")]
    assert got[2][3] == "ok" and got[3][3] in ("ok", "skipped")
    for a in man["artifacts"][:3]:
        assert a["sha256"] == sha256_file(d / a["path"]) and a["bytes"] == (d / a["path"]).stat().st_size
        p = a["parity"]
        assert p["batches"] == [1, 2, 7] and p["top1_agreement"] == 1.0
        assert p["max_abs"] <= p["tolerance"]["atol"] + p["tolerance"]["rtol"] * 1e3
    # the eager baseline is rebuilt from the checkpoint copy, and the artifacts match it
    model, meta = load_checkpoint(d / "model.safetensors")
    assert meta["weights"] == "random-init" and man["checkpoint"]["sha256"] == sha256_file(d / "model.safetensors")
    x = _inputs()
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()
    ts = torch.jit.load(str(d / "model.ts"))
    sess = ort.InferenceSession(str(d / "model.onnx"), providers=["CPUExecutionProvider"])
    for b in (1, 2, 5):
        with torch.no_grad():
            out_ts = ts(torch.from_numpy(x[:b])).numpy()
        out_onnx = sess.run(["logits"], {"bands": x[:b]})[0]
        np.testing.assert_allclose(out_ts, ref[:b], atol=1e-4, rtol=1e-4)
        np.testing.assert_allclose(out_onnx, ref[:b], atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("arch", ARCHS)
def test_onnx_graph_raw_bands_only_bn_folded_metadata(exported, arch):
    d = _dir(exported, arch)
    man = json.loads((d / "manifest.json").read_text())
    rec = next(a for a in man["artifacts"] if a["runtime"] == "onnxruntime")
    proto = onnx.load(str(d / "model.onnx"))
    inits = {i.name for i in proto.graph.initializer}
    inputs = [i for i in proto.graph.input if i.name not in inits]
    assert len(inputs) == 1 and inputs[0].name == "bands"
    dims = [x.dim_param or x.dim_value for x in inputs[0].type.tensor_type.shape.dim]
    assert dims == ["N", 6, 32, 32]
    assert [o.name for o in proto.graph.output] == ["logits"]
    assert proto.graph.output[0].type.tensor_type.shape.dim[0].dim_param == "N"
    assert not [n for n in proto.graph.node if n.op_type == "BatchNormalization"]
    assert rec["exporter"] == "dynamo" and rec["fallback_reason"] is None
    assert rec["opset"] == max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")) == 20
    embedded = json.loads({p.key: p.value for p in proto.metadata_props}["drift_edge"])
    for k in ("ratio_pairs", "eps", "ratio_clamp", "normalization", "class_names", "input", "config", "weights"):
        assert embedded[k] == man[k], k
    assert embedded["weights"] == "random-init" and embedded["precision"] == "fp32"
    onnx.checker.check_model(str(d / "model.onnx"), full_check=True)


@pytest.mark.parametrize("arch", ARCHS)
def test_torchscript_extra_files(exported, arch):
    d = _dir(exported, arch)
    man = json.loads((d / "manifest.json").read_text())
    extra = {"drift_edge.json": ""}
    torch.jit.load(str(d / "model.ts"), _extra_files=extra)
    embedded = json.loads(extra["drift_edge.json"])
    for k in ("ratio_pairs", "eps", "normalization", "class_names", "input", "config", "weights", "arch"):
        assert embedded[k] == man[k], k
    ts = next(a for a in man["artifacts"] if a["runtime"] == "torchscript")
    assert any("torch.jit.trace" in w for w in ts["deprecations"])  # recorded, not silenced


def test_manifest_random_init_contract(exported):
    man = exported[1]["drift"]
    assert man["schema_version"] == 1 and man["weights"] == "random-init"
    assert man["eval"]["accuracy"] is None and man["eval"]["split"] == "test"
    assert man["input"] == {"name": "bands", "shape": ["N", 6, 32, 32], "dtype": "float32",
                            "band_names": ["blue", "green", "red", "red_edge", "nir", "panchromatic"],
                            "scale": "DN/65535"}
    assert man["output"] == {"name": "logits", "shape": ["N", 2]}
    assert len(man["ratio_pairs"]) == 30 and man["class_names"] == ["soil", "oil"]
    assert man["params"] == sum(p.numel() for p in create_model("drift", "tiny").parameters())
    assert man["gflops"] > 0 and isinstance(man["host_isa"]["avx2"], bool)
    assert all(a["accuracy"] is None for a in man["artifacts"])
    on_disk = json.loads((_dir(exported, "drift") / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(man))


def test_fold_batchnorm_keeps_differential_branch():
    torch.manual_seed(1)
    model = create_model("drift", "tiny").eval()
    for m in model.modules():   # non-trivial BN statistics, so a wrong fold would show
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
    folded = fold_batchnorm(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    assert isinstance(folded.diff.bn, torch.nn.Identity) and folded.diff.conv.bias is not None
    x = torch.from_numpy(_inputs())
    with torch.no_grad():
        torch.testing.assert_close(folded(x), model(x), atol=1e-4, rtol=1e-4)
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # original untouched


def test_legacy_fallback_records_reason_and_folds(tmp_path):
    import onnxruntime as ort

    model = create_model("raw-only", "tiny").eval()
    x = torch.from_numpy(_inputs())
    rec = onnx_export.export_onnx(model, tmp_path / "m.onnx", x[:2], "{}", force_legacy="test: forced")
    assert rec["exporter"] == "legacy" and rec["fallback_reason"] == "test: forced"
    assert rec["opset"] == 20 and "BatchNormalization" not in rec["op_census"]
    sess = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    with torch.no_grad():
        ref = model(x).numpy()
    np.testing.assert_allclose(sess.run(None, {"bands": x.numpy()})[0], ref, atol=1e-4, rtol=1e-4)


def test_validation_reports_disagreement():
    x = np.arange(9, dtype=np.float32)[:, None, None, None] * np.ones((9, 6, 8, 8), np.float32)
    ref = np.stack([np.linspace(-1, 1, 9), np.linspace(1, -1, 9)], 1).astype(np.float32)

    def fn(batch):  # sample i is recognised by its pixel value; wrong on sample 2 (class flipped)
        idx = batch[:, 0, 0, 0].astype(int)
        out = ref[idx].copy()
        out[idx == 2] *= -1
        return out

    tol = parity.tolerance_for("tiny")
    res = validate_artifact(fn, x, ref, tol, names=[f"s{i}" for i in range(9)])
    assert not res["ok"] and res["top1_agreement"] < 1.0 and res["max_abs"] == pytest.approx(1.0)
    assert {f["sample"] for f in res["failures"]} == {"s2"} and {f["batch"] for f in res["failures"]} == {1, 2, 7}
    assert "s2" in parity.failure_table([{"arch": "a", "artifact": "m", **f} for f in res["failures"]])
    good = validate_artifact(lambda b: ref[b[:, 0, 0, 0].astype(int)] + 1e-6, x, ref, tol)
    assert good["ok"] and good["max_abs"] == pytest.approx(1e-6, rel=0.05) and good["failures"] == []
    # a near-tie (margin within tolerance) flipping is not a disagreement; a clear flip is
    tie = parity.compare(np.array([[1.0, 1.0 + 1e-5]]), np.array([[1.0 + 1e-5, 1.0]]), tol)
    assert tie["ok"] and tie["ties"] == 1


def _snapshot(d: Path) -> dict:
    return {p.name: sha256_file(p) for p in sorted(d.iterdir())}


def test_interrupted_reexport_keeps_previous(tmp_path, monkeypatch):
    export_arch("raw-only", "tiny", tmp_path, formats="torchscript", random_init=True, quantize="none", progress=False)
    d = tmp_path / "tiny" / "raw-only"
    before = _snapshot(d)

    def boom(*a, **k):
        raise RuntimeError("simulated crash midway through the export")
    monkeypatch.setattr(onnx_export, "export_onnx", boom)
    with pytest.raises(RuntimeError, match="simulated crash"):
        export_arch("raw-only", "tiny", tmp_path, random_init=True, quantize="none", progress=False)
    assert _snapshot(d) == before
    assert sorted(p.name for p in (tmp_path / "tiny").iterdir()) == ["raw-only"]  # no staging/.old dirs


def test_cli_validation_failure_exits_1_and_keeps_previous(tmp_path, monkeypatch, capsys):
    args = ["export", "--arch", "raw-only", "--formats", "torchscript", "--random-init", "--quantize", "none",
            "--out", str(tmp_path), "--quiet"]
    assert cli.main(args) == 0
    d = tmp_path / "tiny" / "raw-only"
    before = _snapshot(d)
    monkeypatch.setitem(parity.TOLERANCES, "tiny", {"atol": -1.0, "rtol": 0.0, "top1": 1.0})
    assert cli.main(args) == 1
    err = capsys.readouterr().err
    assert "disagree with eager PyTorch" in err and "all-zero" in err and "model.ts" in err
    assert _snapshot(d) == before
    assert sorted(p.name for p in (tmp_path / "tiny").iterdir()) == ["raw-only"]


@pytest.mark.parametrize("argv, msg", [
    (["--arch", "resnet"], "resnet"),
    (["--preset", "huge", "--random-init"], "huge"),
    (["--formats", "tflite", "--random-init"], "tflite"),
    (["--quantize", "fp8", "--random-init"], "fp8"),
    (["--formats", "torchscript", "--random-init"], "onnx"),        # int8 needs the ONNX export
    (["--arch", "drift,raw-only", "--checkpoint", "a.safetensors"], "one per architecture"),
])
def test_cli_bad_input_exits_2(tmp_path, capsys, argv, msg):
    assert cli.main(["export", "--out", str(tmp_path), *argv]) == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "tiny").exists() or not any((tmp_path / "tiny").iterdir())


def test_cli_paper_without_checkpoint_exits_2(tmp_path, capsys):
    rc = cli.main(["export", "--preset", "paper", "--arch", "drift", "--out", str(tmp_path / "e"),
                   "--checkpoints-root", str(tmp_path / "none"), "--quantize", "none"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "drift-edge train" in err and "--random-init" in err
    assert not (tmp_path / "e").exists()


def test_cli_corrupt_checkpoint_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00garbage" * 10)
    rc = cli.main(["export", "--arch", "drift", "--checkpoint", str(bad), "--out", str(tmp_path / "e"),
                   "--quantize", "none"])
    assert rc == 2 and "corrupt" in capsys.readouterr().err


@pytest.mark.slow
def test_trained_checkpoint_export_with_int8(tmp_path):
    pytest.importorskip("drift_edge.train")
    pytest.importorskip("drift_edge.quantize")
    from drift_edge.train import recipe_for, train_model

    ck = tmp_path / "raw-only.safetensors"
    train_model("raw-only", "tiny", recipe=recipe_for("raw-only", "tiny", epochs=2), out=ck, progress=False)
    man = export_arch("raw-only", "tiny", tmp_path / "e", checkpoint=ck, progress=False)
    assert man["weights"] == "trained" and 0.0 <= man["eval"]["accuracy"] <= 1.0
    assert man["checkpoint"]["sha256"] == sha256_file(ck) and man["checkpoint"]["source"] == str(ck)
    by = {(a["runtime"], a["precision"]): a for a in man["artifacts"]}
    assert set(by) == ({(r, p) for r in ("torchscript", "onnxruntime") for p in ("fp32", "int8-dynamic", "int8-static")}
                       | {("openvino", p) for p in ("fp32", "bf16", "int8-static")})
    for (r, p), a in by.items():
        f = tmp_path / "e" / "tiny" / "raw-only" / a["path"]
        if a["status"] == "skipped":
            continue
        assert f.is_file() and a["sha256"] == sha256_file(f), a["path"]
        if p == "fp32":
            assert a["status"] == "ok" and a["accuracy"] == man["eval"]["accuracy"] and a["accuracy_delta"] == 0.0
        else:   # a trained int8 variant is judged: one of the three verdicts, the one its retention table gives
            # (which one is the host's int8 numerics: an AVX2 host's 7-bit weights lose more than a VNNI host's)
            assert a["status"] in ("ok", "failed-tolerance", "inconclusive"), (a["path"], a.get("error"))
            verdict = (a.get("retention") or {}).get("verdict")
            assert verdict is None or verdict == a["status"], (a["path"], verdict, a["status"])
    from drift_edge.fileio import MARKER
    assert not [p for p in (tmp_path / "e" / "tiny" / "raw-only").iterdir() if p.name.startswith(".") and p.name != MARKER]


def test_formats_without_torchscript_write_no_torchscript_int8(tmp_path):
    # CI exports onnx,openvino only: the FX int8 build (and its calibration) must not run behind its back
    man = export_arch("raw-only", "tiny", tmp_path, formats="onnx", random_init=True, quantize="static",
                      progress=False)
    runtimes = {(a["runtime"], a["precision"]) for a in man["artifacts"]}
    assert runtimes == {("onnxruntime", "fp32"), ("onnxruntime", "int8-static")}
    assert not list((tmp_path / "tiny" / "raw-only").glob("*.ts"))
