"""OpenVINO runtime: IR round trip with embedded metadata, fp32 parity as tight as ONNX's, bf16
labelled bf16, NNCF int8 really quantised (op counts), threads read back, skip records where
OpenVINO cannot run, and telemetry that sends nothing.

The model is the tiny DRIFT with random-init weights (parity needs no training); where accuracy
matters the labels are the fp32 model's own argmax, so any int8 error shows as a drop. Tests that
need openvino / nncf skip cleanly where they are not installed; the skip-record and telemetry
environment tests run everywhere.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from drift_edge import telemetry
from drift_edge.parity import edge_cases, tolerance_for, validate_artifact
from drift_edge.backends.openvino import availability

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True, scope="session")
def _no_telemetry():
    """Before any fixture of this module imports onnxruntime, openvino or nncf."""
    telemetry.disable_telemetry()


@pytest.fixture
def fresh_availability():
    availability._probe.cache_clear()
    yield
    availability._probe.cache_clear()   # recomputed on next use, after monkeypatch has undone its changes


# ---------------------------------------------------------------- shared tiny export
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Random-init tiny DRIFT exported to ONNX by the real exporter, its eager model, and
    validation data laid out as the export pipeline does (edge cases first)."""
    pytest.importorskip("openvino")
    import torch

    from drift_edge.checkpoint import load_checkpoint
    from drift_edge.export import export_arch
    from drift_edge.runtime import read_metadata
    root = tmp_path_factory.mktemp("ov-tiny")
    export_arch("drift", "tiny", root, random_init=True, formats=("onnx",), quantize="none", progress=False)
    d = root / "tiny" / "drift"
    model, _ = load_checkpoint(d / "model.safetensors")
    model.eval()
    cfg = model.config
    rng = np.random.default_rng(0)
    shape = (cfg.n_bands, *cfg.input_size)
    x = (rng.uniform(0.02, 0.6, (64, *shape)) * rng.uniform(0.2, 1.6, (64, 1, 1, 1))).astype(np.float32)
    cases, names = edge_cases(cfg.n_bands, cfg.input_size)
    ex = x[32:]
    vx = np.concatenate([cases, ex])
    with torch.no_grad():
        ref = model(torch.from_numpy(vx)).numpy()
    return {"dir": d, "onnx": d / "model.onnx", "meta": read_metadata(d / "model.onnx"), "model": model,
            "calib": x[:32], "eval_x": ex, "vx": vx, "ref": ref, "n_cases": len(cases),
            "names": names + [f"test[{i}]" for i in range(len(ex))], "labels": ref[len(cases):].argmax(1)}


@pytest.fixture(scope="module")
def ir(tiny, tmp_path_factory):
    from drift_edge.backends.openvino import convert_to_ir
    out = tmp_path_factory.mktemp("ov-ir")
    return convert_to_ir(tiny["onnx"], out, {**tiny["meta"], "precision": "fp32"})


# ---------------------------------------------------------------- availability and skip records
def test_available_reports_a_reason():
    ok, reason = availability.openvino_available()
    assert isinstance(ok, bool) and isinstance(reason, str) and reason


def test_not_installed_gives_skip_records_not_a_crash(monkeypatch, fresh_availability, tmp_path):
    from drift_edge.backends.openvino import compiled
    from drift_edge.backends.openvino.build import openvino_variants
    monkeypatch.setitem(sys.modules, "openvino", None)   # `import openvino` now raises ImportError
    ok, reason = availability.openvino_available(refresh=True)
    assert not ok and "not installed" in reason
    x = np.zeros((3, 6, 32, 32), np.float32)
    recs = openvino_variants(tmp_path / "model.onnx", tmp_path, metadata={}, val_x=x, val_ref=np.zeros((3, 2)),
                             tolerance=tolerance_for("tiny"), calib_x=x)
    assert [r["precision"] for r in recs] == ["fp32", "bf16", "int8-static"]
    for r in recs:
        assert r["status"] == "skipped" and r["runtime"] == "openvino" and "not installed" in r["reason"]
        assert r["sha256"] is None and r["path"].endswith(".xml")
    with pytest.raises(compiled.Unsupported, match="not installed"):
        compiled.compile_ir(tmp_path / "model.xml", threads=1)
    assert not list(tmp_path.iterdir())   # nothing written


def test_importing_the_package_imports_no_runtime():
    code = ("import sys, drift_edge.backends, drift_edge.backends.openvino, drift_edge.telemetry; "
            "print(sorted(m for m in ('openvino', 'nncf', 'torch', 'onnxruntime') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.stdout.strip() == "[]"


def test_no_cpu_plugin_is_a_reason(monkeypatch, fresh_availability):
    ov = pytest.importorskip("openvino")

    class NoCPU:
        available_devices = ("GPU",)
    monkeypatch.setattr(ov, "Core", NoCPU)
    ok, reason = availability.openvino_available(refresh=True)
    assert not ok and "no CPU plugin" in reason


# ---------------------------------------------------------------- IR files
def test_ir_round_trip_embeds_metadata(ir, tiny, monkeypatch):
    from drift_edge.backends.openvino import read_ir_metadata, read_ir_weights_info
    xml, binf = ir["xml"], ir["bin"]
    assert xml.name == "model.xml" and binf.name == "model.bin"
    assert sorted(p.name for p in xml.parent.iterdir()) == ["model.bin", "model.xml"]   # no temp files left
    monkeypatch.setitem(sys.modules, "openvino", None)   # reading the metadata needs no openvino
    meta = read_ir_metadata(xml)
    assert meta == {**tiny["meta"], "precision": "fp32"}
    assert meta["input"]["shape"][1:] == [6, 32, 32] and meta["class_names"] == tiny["meta"]["class_names"]
    w = read_ir_weights_info(xml)
    assert w == {"path": "model.bin", "sha256": ir["bin_sha256"], "bytes": binf.stat().st_size}


def test_ir_weights_are_fp32(ir):
    text = ir["xml"].read_text()
    assert 'element_type="f32"' in text and 'element_type="f16"' not in text   # compress_to_fp16=False


def test_ir_loaded_by_openvino_keeps_metadata(ir, tiny):
    import openvino as ov
    m = ov.Core().read_model(str(ir["xml"]))
    assert json.loads(m.get_rt_info(["drift_edge"]).astype(str)) == {**tiny["meta"], "precision": "fp32"}


def test_tampered_weights_are_refused(ir, tmp_path):
    import shutil

    from drift_edge.backends.openvino import compile_ir, verify_ir_weights
    from drift_edge.runtime import IntegrityError
    xml, binf = tmp_path / "model.xml", tmp_path / "model.bin"
    shutil.copy(ir["xml"], xml)
    shutil.copy(ir["bin"], binf)
    assert verify_ir_weights(xml) == binf
    data = bytearray(binf.read_bytes())
    data[len(data) // 2] ^= 0xFF
    binf.write_bytes(bytes(data))
    with pytest.raises(IntegrityError, match="sha256"):
        verify_ir_weights(xml)
    with pytest.raises(IntegrityError):
        compile_ir(xml, threads=1)


def test_not_an_ir_is_bad_input(tmp_path):
    from drift_edge.errors import BadInput
    from drift_edge.backends.openvino import read_ir_metadata
    p = tmp_path / "model.xml"
    p.write_text('<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "b">]><net/>')
    with pytest.raises(BadInput, match="DTD"):
        read_ir_metadata(p)
    p.write_text("<html/>")
    with pytest.raises(BadInput, match="not an OpenVINO IR"):
        read_ir_metadata(p)


@pytest.mark.parametrize("decl", ['<!DOCTYPE net [<!ENTITY a "b">]>', "<!DOCTYPE net>"])
def test_both_ir_readers_refuse_a_declaration_however_far_in(tmp_path, decl):
    """The manifest-side reader (artifacts.read_metadata) and the IR reader are one: a DTD after a
    long comment (past any fixed-size head check) is refused as the parser meets it, before any
    entity expands."""
    from drift_edge.artifacts import read_metadata
    from drift_edge.errors import BadInput
    from drift_edge.backends.openvino import read_ir_metadata
    p = tmp_path / "model.xml"
    p.write_text('<?xml version="1.0"?><!--' + "x" * 10000 + "-->" + decl
                 + '<net><rt_info><drift_edge value="{}"/></rt_info></net>')
    for reader in (read_metadata, read_ir_metadata):
        with pytest.raises(BadInput, match="DTD"):
            reader(p)


# ---------------------------------------------------------------- compile, precisions, threads
@pytest.mark.isa_sensitive
def test_fp32_parity_as_tight_as_onnx(ir, tiny):
    from drift_edge.backends.openvino import compile_ir
    c = compile_ir(ir["xml"], threads=1, precision="fp32")
    assert c.hint == "f32" and c.properties["INFERENCE_PRECISION_HINT"] == "f32"
    assert c.execution_precision == "f32"
    par = validate_artifact(c, tiny["vx"], tiny["ref"], tolerance_for("tiny"), tiny["names"])
    assert par["ok"], par["failures"][:5]
    assert par["top1_agreement"] == 1.0


@pytest.mark.parametrize("threads", [1, 2])
def test_threads_read_back_equal_the_request(ir, threads):
    if threads > (os.cpu_count() or 1):
        pytest.skip(f"host has fewer than {threads} cores")
    from drift_edge.backends.openvino import compile_ir
    c = compile_ir(ir["xml"], threads=threads, precision="fp32", batch=1)
    assert c.threads_in_force == threads and c.note is None
    p = c.properties
    assert p["PERFORMANCE_HINT"] == "LATENCY" and p["NUM_STREAMS"] == 1
    assert p["ENABLE_HYPER_THREADING"] is False and p["EXECUTION_MODE_HINT"] == "PERFORMANCE"
    rec = c.record()
    assert rec["threads_requested"] == rec["threads_in_force"] == threads and rec["static_batch"] == 1


def test_static_batch_still_runs_other_batch_sizes(ir, tiny):
    from drift_edge.backends.openvino import compile_ir
    c = compile_ir(ir["xml"], threads=1, precision="fp32", batch=1)
    one = c(tiny["vx"][:1])
    seven = c(tiny["vx"][:7])
    assert one.shape == (1, 2) and seven.shape == (7, 2)
    np.testing.assert_allclose(seven[:1], one, rtol=1e-4, atol=1e-5)


@pytest.mark.isa_sensitive
def test_bf16_runs_where_supported_and_is_labelled_bf16(ir, tiny):
    from drift_edge.backends.openvino import Unsupported, bf16_supported, compile_ir
    ok, reason = bf16_supported()
    if not ok:
        with pytest.raises(Unsupported):
            compile_ir(ir["xml"], threads=1, precision="bf16")
        assert reason
        return
    c = compile_ir(ir["xml"], threads=1, precision="bf16")
    assert c.precision == "bf16" and c.hint == "bf16"
    assert c.properties["INFERENCE_PRECISION_HINT"] == "bf16"
    assert c.execution_precision == "bf16"
    out = c(tiny["vx"])
    cos = (out * tiny["ref"]).sum(1) / (np.linalg.norm(out, axis=1) * np.linalg.norm(tiny["ref"], axis=1))
    assert np.isfinite(out).all() and cos.min() > 0.95


def test_host_without_bf16_skips_bf16_and_keeps_int8_float_layers_f32(tiny, ir, tmp_path, monkeypatch):
    pytest.importorskip("nncf")
    from drift_edge.backends.openvino import compiled
    from drift_edge.backends.openvino.build import openvino_variants
    real = compiled.host_precisions()
    monkeypatch.setattr(compiled, "host_precisions", lambda: {**real, "reduced": None, "device": "old CPU",
                                                              "optimization_capabilities": ["FP32", "INT8"]})
    with pytest.raises(compiled.Unsupported, match="no bf16"):
        compiled.compile_ir(ir["xml"], threads=1, precision="bf16")
    recs = openvino_variants(tiny["onnx"], tmp_path, metadata=tiny["meta"], val_x=tiny["vx"], val_ref=tiny["ref"],
                             tolerance=tolerance_for("tiny"), n_cases=tiny["n_cases"], calib_x=tiny["calib"],
                             precisions=("bf16", "int8-static"), threads=1)
    bf, q = recs
    assert bf["status"] == "skipped" and "bf16" in bf["reason"] and bf["precision"] == "bf16"
    assert q["status"] == "ok" and q["int8_float_precision"] == "f32"
    assert q["openvino"]["inference_precision_hint"] == "f32"


@pytest.mark.isa_sensitive
def test_fp32_is_f32_even_where_the_default_is_reduced(ir):
    from drift_edge.backends.openvino import compile_ir, host_precisions
    hp = host_precisions()
    assert hp["default_inference_precision"] in ("f32", "bf16", "f16")
    c = compile_ir(ir["xml"], threads=1, precision="fp32")
    assert c.properties["INFERENCE_PRECISION_HINT"] == "f32"   # never the host default


def test_wrong_precision_for_the_ir_is_bad_input(ir):
    from drift_edge.errors import BadInput
    from drift_edge.backends.openvino import compile_ir
    with pytest.raises(BadInput, match="int8"):
        compile_ir(ir["xml"], threads=1, precision="int8-static")
    with pytest.raises(BadInput, match="unknown"):
        compile_ir(ir["xml"], threads=1, precision="fp16")


# ---------------------------------------------------------------- NNCF int8
@pytest.fixture(scope="module")
def quantized(ir, tiny):
    pytest.importorskip("nncf")
    import openvino as ov

    from drift_edge.backends.openvino.quantize import quantize_ir
    fp = ov.Core().read_model(str(ir["xml"]))
    q, info = quantize_ir(fp, tiny["calib"])
    return fp, q, info


def test_nncf_int8_inserts_fake_quantize_on_every_conv(quantized):
    from drift_edge.backends.openvino.quantize import fake_quantize_inputs, op_census
    fp, q, info = quantized
    n_conv = op_census(fp)["Convolution"]
    assert op_census(fp).get("FakeQuantize", 0) == 0
    assert info["fake_quantize"] == op_census(q)["FakeQuantize"] > 0
    assert fake_quantize_inputs(q)["Convolution"] == n_conv      # every convolution's activation is int8
    assert info["n_calib"] == 32 and info["settings"]["float_frontend"] is True


def test_front_end_stays_float(quantized, tiny):
    """Default settings keep FakeQuantize out of the ratio front end; a plain nncf.quantize does
    quantise the raw bands in front of the division."""
    from drift_edge.backends.openvino.quantize import (
        fake_quantize_inputs,
        front_end_ops,
        plain_settings,
        quantize_ir,
    )
    fp, q, info = quantized
    fe = front_end_ops(fp)
    kinds = {op.get_friendly_name(): op.get_type_name() for op in fp.get_ops()}
    assert "Divide" in {kinds[n] for n in fe} and set(info["ignored_ops"]) == set(fe)
    assert "Divide" not in fake_quantize_inputs(q) and "Gather" not in fake_quantize_inputs(q)
    plain, pinfo = quantize_ir(fp, tiny["calib"], plain_settings())
    assert "Divide" in fake_quantize_inputs(plain) and pinfo["ignored_ops"] == []


@pytest.mark.isa_sensitive
def test_int8_runs_int8_on_the_cpu(quantized, tmp_path, tiny):
    from drift_edge.backends.openvino import compile_ir, save_ir
    from drift_edge.backends.openvino.census import int8_mac_share
    _, q, _ = quantized
    xml = tmp_path / "model.int8-static.xml"
    save_ir(q, xml, {**tiny["meta"], "precision": "int8-static", "openvino": {"inference_precision": "f32"}})
    c = compile_ir(xml, threads=1, precision="int8-static")
    assert c.hint == "f32"
    conv = c.runtime_precisions["Convolution"]
    assert sum(n for p, n in conv.items() if p in ("u8", "i8")) == sum(conv.values())
    share = int8_mac_share(c.compiled_model, q)
    assert share["int8_mac_share"] > 0.99 and share["macs_total"] > 0
    out = c(tiny["vx"])
    assert out.shape == tiny["ref"].shape and np.isfinite(out).all()
    with pytest.raises(Exception, match="float"):
        compile_ir(xml, threads=1, precision="fp32")


def test_ignored_module_scopes_stay_float(quantized, tiny):
    from drift_edge.backends.openvino.quantize import ops_in_scopes, quantize_ir
    fp, _, _ = quantized
    names = ops_in_scopes(fp, ["head"])
    assert names and all("linear" in n for n in names)
    q, _ = quantize_ir(fp, tiny["calib"], excluded_scopes=["head"])
    feeds = {t.get_node().get_friendly_name() for op in q.get_ops() if op.get_type_name() == "FakeQuantize"
             for t in op.output(0).get_target_inputs()}
    assert not set(names) & feeds


def test_accuracy_aware_quantisation_runs(quantized, tiny):
    from drift_edge.backends.openvino.quantize import quantize_ir_accuracy_aware
    fp, _, plain = quantized
    _, info = quantize_ir_accuracy_aware(fp, tiny["calib"][:16], tiny["eval_x"][:16], tiny["labels"][:16],
                                         max_drop_pts=0.0, max_num_iterations=1)
    assert info["engine"] == "nncf.quantize_with_accuracy_control" and info["max_drop_pts"] == 0.0
    assert 0 < info["fake_quantize"] <= plain["fake_quantize"]


# ---------------------------------------------------------------- records
def test_missing_nncf_gives_an_int8_skip_record(tiny, tmp_path, monkeypatch):
    from drift_edge.backends.openvino.build import openvino_variants
    monkeypatch.setitem(sys.modules, "nncf", None)
    (r,) = openvino_variants(tiny["onnx"], tmp_path, metadata=tiny["meta"], val_x=tiny["vx"], val_ref=tiny["ref"],
                             tolerance=tolerance_for("tiny"), n_cases=tiny["n_cases"], calib_x=tiny["calib"],
                             precisions=("int8-static",), threads=1)
    assert r["status"] == "skipped" and "nncf is not installed" in r["reason"]
    assert r["path"] == "model.int8-static.xml" and not (tmp_path / r["path"]).exists()


@pytest.mark.isa_sensitive
def test_records_have_the_manifest_shape(tiny, tmp_path):
    from drift_edge.fileio import sha256_file
    from drift_edge.backends.openvino.build import openvino_variants
    pytest.importorskip("nncf")
    recs = openvino_variants(tiny["onnx"], tmp_path, metadata=tiny["meta"], val_x=tiny["vx"], val_ref=tiny["ref"],
                             tolerance=tolerance_for("tiny"), val_names=tiny["names"], n_cases=tiny["n_cases"],
                             eval_y=tiny["labels"], calib_x=tiny["calib"], weights="random-init", threads=1)
    by = {r["precision"]: r for r in recs}
    assert set(by) == {"fp32", "bf16", "int8-static"}
    assert by["fp32"]["status"] == "ok" and by["fp32"]["parity"]["tolerance"] == tolerance_for("tiny")
    for p, r in by.items():
        if r["status"] == "skipped":
            assert p == "bf16" and r["reason"]
            continue
        assert r["status"] == "ok", r.get("error")
        assert r["runtime"] == "openvino" and (tmp_path / r["path"]).is_file()
        assert r["sha256"] == sha256_file(tmp_path / r["path"])
        (comp,) = r["companions"]
        assert comp["path"].endswith(".bin") and comp["sha256"] == sha256_file(tmp_path / comp["path"])
        ov = r["openvino"]
        assert ov["version"] and ov["threads_in_force"] == 1 and ov["execution_precision"]
        for k in ("accuracy", "f1", "accuracy_delta", "top1_agreement", "logit_cosine", "int8_mac_share"):
            assert k in r
    assert by["fp32"]["path"] == "model.xml" and by["fp32"]["openvino"]["inference_precision_hint"] == "f32"
    q = by["int8-static"]
    assert q["path"] == "model.int8-static.xml" and q["n_calib"] == 32 and q["int8_mac_share"] > 0.99
    assert q["nncf"]["nncf_version"] and q["nncf"]["settings"]["preset"] == "performance"
    assert q["accuracy_note"]   # random weights: retention not judged
    from drift_edge.backends.openvino import bf16_supported
    want = "bf16" if bf16_supported()[0] else "f32"
    assert q["int8_float_precision"] == want == q["openvino"]["inference_precision_hint"]
    from drift_edge.backends.openvino import read_ir_metadata
    assert read_ir_metadata(tmp_path / q["path"])["quantization"]["n_calib"] == 32
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.bin", "model.int8-static.bin",
                                                          "model.int8-static.xml", "model.xml"]


def test_failed_tolerance_falls_back_to_accuracy_control(tiny, tmp_path, monkeypatch):
    """Control flow on trained weights: plain int8 that misses the tolerance is rebuilt with
    quantize_with_accuracy_control (a stand-in here, to keep the test fast)."""
    pytest.importorskip("nncf")
    from drift_edge.backends.openvino.build import openvino_variants
    from drift_edge.backends.openvino import quantize as nncf_int8
    calls = []

    def fake_aware(model, calib_x, val_x, val_y, *, max_drop_pts, settings):
        calls.append((len(val_x), max_drop_pts))
        q, info = nncf_int8.quantize_ir(model, calib_x, settings)
        return q, {**info, "engine": "nncf.quantize_with_accuracy_control", "max_drop_pts": max_drop_pts}
    monkeypatch.setattr(nncf_int8, "quantize_ir_accuracy_aware", fake_aware)
    recs = openvino_variants(tiny["onnx"], tmp_path, metadata=tiny["meta"], val_x=tiny["vx"], val_ref=tiny["ref"],
                             tolerance=tolerance_for("tiny"), n_cases=tiny["n_cases"], eval_y=tiny["labels"],
                             calib_x=tiny["calib"], weights="trained", tolerance_pts=-1000.0,  # can never pass
                             precisions=("int8-static",), threads=1)
    (r,) = recs
    assert calls == [(len(tiny["eval_x"]), -1000.0)]
    assert r["status"] in ("failed-tolerance", "inconclusive") and "the -1000 pts tolerance" in r["failure"]
    # the shared ladder: NNCF's accuracy control, then the named scopes in float through plain NNCF
    assert [a["engine"] for a in r["attempts"]] == ["nncf.quantize", "nncf.quantize_with_accuracy_control",
                                                    "nncf.quantize"]
    assert [a["stage"] for a in r["attempts"]] == ["default", "accuracy-control", "named-scopes"]
    # the named scopes that hold a weighted op of the IR (ignored_scope keeps those float)
    assert "head" in r["attempts"][2]["excluded"] and set(r["attempts"][2]["excluded"]) <= {"enc_r.stem.0", "diff", "head"}
    assert r["fallback"]["n_attempts"] == 3 and "no attempt within the tolerance" in r["fallback"]["why"]
    kept = min(r["attempts"], key=lambda a: a["drop_pts"])      # none passes: the smallest drop is kept
    assert r["fallback"]["chosen"] == kept["label"] and r["accuracy_delta"] == kept["accuracy_delta"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.int8-static.bin", "model.int8-static.xml"]


# ---------------------------------------------------------------- telemetry
def test_disable_telemetry_sets_the_documented_env(monkeypatch, tmp_path):
    monkeypatch.setenv("HOME", str(tmp_path))
    for k in telemetry.OPT_OUT_ENV:
        monkeypatch.delenv(k, raising=False)
    assert not telemetry.telemetry_disabled()
    out = telemetry.disable_telemetry()
    assert os.environ["OPENVINO_TELEMETRY_OPTOUT"] == "1" and os.environ["NNCF_CI"] == "1"
    assert os.environ["ORT_DISABLE_TELEMETRY"] == "1"
    assert telemetry.telemetry_disabled() and out["env"] == telemetry.OPT_OUT_ENV
    assert telemetry.disable_telemetry()["env"] == out["env"]   # idempotent
    assert list(tmp_path.iterdir()) == []                      # nothing written into the home
    assert telemetry.consent_file_status()["exists"] is False


_PROBE = r"""
import json, os, socket, sys
attempts = {"connect": 0, "urlopen": 0, "sender": 0, "process": 0}
def refuse(*a, **k):
    attempts["connect"] += 1
    raise OSError("network disabled by the test")
socket.socket.connect = refuse
socket.socket.connect_ex = refuse
socket.create_connection = refuse
import urllib.request
def no_urlopen(*a, **k):
    attempts["urlopen"] += 1
    raise OSError("network disabled by the test")
urllib.request.urlopen = no_urlopen
import multiprocessing
_start = multiprocessing.Process.start
def counted_start(self):
    attempts["process"] += 1
    raise OSError("no telemetry subprocess")
multiprocessing.Process.start = counted_start
if sys.argv[1] == "opt-out":
    from drift_edge.telemetry import disable_telemetry
    disable_telemetry()
try:
    from openvino_telemetry.utils import sender
    def counted_send(self, backend, message):
        attempts["sender"] += 1          # recorded, never sent
    sender.TelemetrySender.send = counted_send
except ImportError:
    pass
import numpy as np, openvino as ov, nncf
m = ov.convert_model(sys.argv[2])                  # OVC: reports conversions
x = np.random.default_rng(0).uniform(0, 0.6, (4, 6, 32, 32)).astype(np.float32)
q = nncf.quantize(m, nncf.Dataset([x[i:i + 1] for i in range(4)]), subset_size=4)   # NNCF: reports quantize calls
print("@@" + json.dumps({**attempts, "fq": sum(op.get_type_name() == "FakeQuantize" for op in q.get_ops()),
                         "home": sorted(os.listdir(os.environ["HOME"]))}))
"""


def _probe(mode: str, onnx_path: Path, home: Path) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in (*telemetry.OPT_OUT_ENV, "CI", "TF_BUILD", "JENKINS_URL")}
    env.update(HOME=str(home), PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(_PROBE), mode, str(onnx_path)], env=env, check=False,
                         capture_output=True, text=True, timeout=300, cwd=str(home))
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("@@")), None)
    assert line, out.stdout[-2000:] + out.stderr[-2000:]
    return json.loads(line[2:])


@pytest.mark.slow
def test_no_network_and_no_home_files_with_telemetry_disabled(tiny, tmp_path):
    """A fresh interpreter (NNCF stubs its telemetry under pytest, so not this one): with the
    opt-out, converting and quantising attempts no connection, queues no telemetry message and
    writes nothing into HOME. Without it (the control), the same code does queue messages and
    writes ~/intel, which shows the probe can see telemetry at all."""
    pytest.importorskip("nncf")
    home_on, home_off = tmp_path / "on", tmp_path / "off"
    home_on.mkdir()
    home_off.mkdir()
    on = _probe("opt-out", tiny["onnx"], home_on)
    assert on["fq"] > 0
    assert on["connect"] == on["urlopen"] == on["sender"] == on["process"] == 0, on
    assert on["home"] == [], on
    off = _probe("control", tiny["onnx"], home_off)
    assert off["sender"] > 0 and "intel" in off["home"], off
    assert off["connect"] == 0   # the control's messages were intercepted before any socket


def test_onnxruntime_writes_no_device_id_with_telemetry_disabled(tmp_path):
    """ONNX Runtime >= 1.29 keeps a telemetry device id under ~/.cache/Microsoft unless opted out.
    (No control run here: without the opt-out the native library would try to upload.)"""
    pytest.importorskip("onnxruntime")
    import onnx
    from onnx import TensorProto, helper
    model = helper.make_model(helper.make_graph(
        [helper.make_node("Relu", ["x"], ["y"])], "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 4])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 4])]), opset_imports=[helper.make_opsetid("", 13)])
    path = tmp_path / "relu.onnx"
    onnx.save(model, str(path))
    home = tmp_path / "home"
    home.mkdir()
    code = ("import sys; from drift_edge.telemetry import disable_telemetry; disable_telemetry(); "
            "import numpy as np, onnxruntime as ort; "
            "s = ort.InferenceSession(sys.argv[1], providers=['CPUExecutionProvider']); "
            "print(s.run(None, {'x': np.ones((1, 4), np.float32)})[0].sum())")
    env = {k: v for k, v in os.environ.items() if k not in telemetry.OPT_OUT_ENV}
    env.update(HOME=str(home), PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", code, str(path)], env=env, capture_output=True, text=True,
                         check=False, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "4.0", out.stderr[-1000:]
    assert [p.relative_to(home).as_posix() for p in home.rglob("*")] == []
