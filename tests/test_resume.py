"""An interrupted ``drift-edge run`` resumes: a complete export of the checkpoint the run would
export now is kept; anything stale, incomplete, tampered or random-init is exported again."""
from __future__ import annotations

import json
import shutil

import pytest

from drift_edge.resume import expected_variants, reusable_export
from cli_run import run

FORMATS, MODES = ("onnx",), ("static",)
pytestmark = pytest.mark.slow   # trains and exports a model


@pytest.fixture(scope="module")
def trained_export(tmp_path_factory, trained_raw_only_checkpoint):
    """A trained tiny raw-only checkpoint (one epoch) and its ONNX fp32 + int8-static export."""
    from drift_edge.export import export_arch
    root = tmp_path_factory.mktemp("resume")
    ck = trained_raw_only_checkpoint
    export_arch("raw-only", "tiny", root / "exports", checkpoint=ck, formats=FORMATS, quantize="static",
                progress=False, ort_activation="uint8")
    return root / "exports" / "tiny" / "raw-only", ck


def test_expected_variants_follow_formats_and_modes():
    assert expected_variants(("onnx",), ("static",)) == {("onnxruntime", "fp32"), ("onnxruntime", "int8-static")}
    ov = expected_variants(("openvino",), ())
    assert ov == {("openvino", "fp32"), ("openvino", "bf16")}       # bf16: a record (maybe a skip) always


def test_a_complete_export_of_the_same_checkpoint_is_kept(trained_export):
    folder, ck = trained_export
    ok, why = reusable_export(folder, ck, FORMATS, MODES)
    assert ok and "sha256" in why


def test_another_checkpoint_or_a_missing_variant_is_exported_again(trained_export, tmp_path):
    folder, ck = trained_export
    other = tmp_path / "other.safetensors"
    other.write_bytes(ck.read_bytes() + b" ")
    assert reusable_export(folder, other, FORMATS, MODES) == (False, f"made from another checkpoint than {other}")
    ok, why = reusable_export(folder, ck, FORMATS, ("dynamic", "static"))
    assert not ok and "onnxruntime:int8-dynamic" in why
    ok, why = reusable_export(folder, ck, ("onnx", "torchscript"), MODES)
    assert not ok and "torchscript:fp32" in why
    assert reusable_export(tmp_path / "none", ck, FORMATS, MODES) == (False, "no export yet")


def test_a_tampered_export_is_exported_again(trained_export, tmp_path):
    folder, ck = trained_export
    copy = tmp_path / "raw-only"
    shutil.copytree(folder, copy)
    with open(copy / "model.int8-static.onnx", "r+b") as f:
        f.seek(100)
        b = f.read(1)
        f.seek(100)
        f.write(bytes([b[0] ^ 0xFF]))
    ok, why = reusable_export(copy, ck, FORMATS, MODES)
    assert not ok and "sha256" in why


def _place_program(folder, name="model.ts", signature=None):
    """What an attacker who can write into the export does: a TorchScript file beside the others and
    a manifest record that hashes it correctly (no signature of this installation)."""
    import hashlib
    data = b"PK\x03\x04 not a model, a program"
    (folder / name).write_bytes(data)
    m = json.loads((folder / "manifest.json").read_text())
    rec = {"path": name, "runtime": "torchscript", "precision": "fp32", "sha256": hashlib.sha256(data).hexdigest(),
           "bytes": len(data), "status": "ok"}
    if signature is not None:
        rec["signature"] = signature
    m["artifacts"].append(rec)
    (folder / "manifest.json").write_text(json.dumps(m))


@pytest.mark.parametrize("signature", [None, {"scheme": "hmac-sha256/v1", "key_id": "0" * 16, "mac": "0" * 64}])
def test_a_program_placed_in_an_export_with_a_rehashed_manifest_is_never_kept(trained_export, tmp_path, signature):
    folder, ck = trained_export
    copy = tmp_path / "raw-only"
    shutil.copytree(folder, copy)
    _place_program(copy, signature=signature)
    ok, why = reusable_export(copy, ck, ("onnx", "torchscript"), ())
    assert not ok and "torchscript:fp32" in why and "signature" in why


def test_a_random_init_export_is_never_kept(tiny_exports, trained_export):
    _, ck = trained_export
    ok, why = reusable_export(tiny_exports / "tiny" / "raw-only", ck, FORMATS, MODES)
    assert not ok and "random-init" in why


def test_run_refuses_a_checkpoint_of_another_recipe_than_asked(trained_export, tmp_path, capsys):
    _, ck = trained_export
    assert run("run", "--arch", "raw-only", "--recipe", "plateau", "--checkpoints-root", ck.parent.parent,
               "--exports", tmp_path / "e", "--reports", tmp_path / "r") == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "paper recipe" in line and "--recipe plateau" in line
    assert not (tmp_path / "e").exists()


def test_export_records_how_its_checkpoint_was_trained(trained_export):
    folder, _ = trained_export
    tr = json.loads((folder / "manifest.json").read_text())["checkpoint"]["training"]
    assert tr["recipe_name"] == "paper" and tr["epochs_run"] == 1 and tr["stop_reason"] == "epoch budget"
    assert tr["plateau_gain_last5_pts"] is None and len(tr["val_accuracy_history"]) == 1
