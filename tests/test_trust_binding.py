"""A signature binds the export an artifact was made for (drift_edge.trust, scheme hmac-sha256/v2):
preset, arch, weights kind, the checkpoint's sha256 and the artifact record (runtime, precision,
path, sha256, bytes). An artifact this installation signed for another export, copied over a file
of this one with a re-hashed manifest, is not "made here" for it; and whatever the signature, the
preset/arch/weights embedded in the artifact must be the manifest's (Artifact.check_identity), so
--trust-code does not load another export's file either (issue #36)."""
from __future__ import annotations

import hashlib
import hmac
import json
import shutil

import numpy as np
import pytest

from drift_edge import runtime
from drift_edge.artifacts import open_export
from drift_edge.errors import BadInput
from drift_edge.resume import reusable_export
from drift_edge.trust import SCHEME, load_key, made_here, message, sign, why_not_made_here

X = np.zeros((1, 6, 32, 32), np.float32)


def copied(tiny_exports, tmp_path, arch):
    dst = tmp_path / "exports" / "tiny" / arch
    shutil.copytree(tiny_exports / "tiny" / arch, dst)
    return dst


def manifest(d):
    return json.loads((d / "manifest.json").read_text())


def rec_of(m, runtime_name="torchscript", precision="fp32"):
    return next(r for r in m["artifacts"] if r["runtime"] == runtime_name and r["precision"] == precision)


def put_over(src_dir, dst_dir, runtime_name="torchscript", *, take_record=False):
    """What an attacker who can write into ``dst_dir`` does: ``src_dir``'s artifact copied over the
    file of the same name, and the manifest re-hashed (keeping its own record's signature, or taking
    the source record whole, signature included)."""
    src = rec_of(manifest(src_dir), runtime_name)
    m = manifest(dst_dir)
    dst = rec_of(m, runtime_name)
    assert src["path"] == dst["path"]
    shutil.copyfile(src_dir / src["path"], dst_dir / dst["path"])
    if take_record:
        dst.clear()
        dst.update(src)
    else:
        data = (dst_dir / dst["path"]).read_bytes()
        dst.update(sha256=hashlib.sha256(data).hexdigest(), bytes=len(data))
    (dst_dir / "manifest.json").write_text(json.dumps(m))
    return dst


@pytest.fixture(scope="module")
def trained_ts(tmp_path_factory, trained_raw_only_checkpoint):
    """A trained tiny raw-only checkpoint (one epoch) and its TorchScript + ONNX fp32 export."""
    from drift_edge.export import export_arch
    root = tmp_path_factory.mktemp("binding")
    ck = trained_raw_only_checkpoint
    export_arch("raw-only", "tiny", root / "exports", checkpoint=ck, formats=("torchscript", "onnx"), quantize="none",
                progress=False)
    return root / "exports" / "tiny" / "raw-only", ck


def test_the_signature_binds_the_export_and_the_record(tiny_exports):
    d = tiny_exports / "tiny" / "drift"
    m = manifest(d)
    ts = rec_of(m)
    sig = ts["signature"]
    assert sig["scheme"] == SCHEME == "hmac-sha256/v2"
    assert sig["export"] == {"preset": "tiny", "arch": "drift", "weights": "random-init",
                             "checkpoint_sha256": m["checkpoint"]["sha256"]}
    want = hmac.new(load_key(), message(sig["export"], ts), hashlib.sha256).hexdigest()
    assert sig["mac"] == want and made_here(ts, m) and made_here(ts, open_export(d))
    doc = json.loads(message(sig["export"], ts))
    assert doc["artifact"] == {"runtime": "torchscript", "precision": "fp32", "path": ts["path"],
                               "sha256": ts["sha256"], "bytes": ts["bytes"], "companions": []}
    for field, value in (("preset", "edge"), ("arch", "raw-only"), ("weights", "trained"),
                         ("checkpoint", {**m["checkpoint"], "sha256": "0" * 64})):
        assert not made_here(ts, {**m, field: value}), field
    for field, value in (("bytes", ts["bytes"] + 1), ("path", "model.int8-static.ts"), ("precision", "int8-static"),
                         ("sha256", "0" * 64)):
        assert not made_here({**ts, field: value}, m), field
    forged = {**sig, "export": {**sig["export"], "arch": "raw-only"}}      # the claim is signed too
    assert not made_here({**ts, "signature": forged}, {**m, "arch": "raw-only"})


def test_the_normal_export_loads(trained_ts):
    folder, _ = trained_ts
    e = open_export(folder)
    ts = e.select("torchscript", "fp32")
    assert made_here(ts, e) and ts.extra("signature")["export"]["weights"] == "trained"
    assert runtime.load(folder, runtime="torchscript", precision="fp32").predict(X).labels
    assert runtime.load(folder, runtime="onnxruntime", precision="fp32").predict(X).labels


@pytest.mark.parametrize("take_record", [False, True])
def test_a_signed_torchscript_of_another_arch_is_refused(tiny_exports, tmp_path, take_record, monkeypatch):
    a = tiny_exports / "tiny" / "raw-only"
    b = copied(tiny_exports, tmp_path, "drift")
    put_over(a, b, take_record=take_record)
    why = "signed here for another export .*tiny/raw-only.*its manifest is tiny/drift" if take_record else \
        "no valid signature of this installation"
    with pytest.raises(BadInput, match="not made by this installation for this export") as ex:
        runtime.load(b, runtime="torchscript", precision="fp32")
    assert len(str(ex.value).splitlines()) == 1
    assert __import__("re").search(why, str(ex.value))
    # --trust-code skips the signature, not the identity the file carries: refused before it loads
    def no_load(*a, **k):
        raise AssertionError("the artifact was loaded")
    monkeypatch.setattr(runtime, "open_session", no_load)
    with pytest.raises(BadInput, match=r"made for another export \(preset tiny, arch raw-only, weights random-init\) "
                                       r"than its manifest describes \(preset tiny, arch drift, weights random-init\)"):
        runtime.load(b, runtime="torchscript", precision="fp32", allow_code=True)
    monkeypatch.undo()
    assert runtime.load(b, runtime="onnxruntime", precision="fp32").runtime == "onnxruntime"   # the rest still loads


def test_a_graph_of_another_arch_is_refused_by_what_it_embeds(tiny_exports, tmp_path):
    a = tiny_exports / "tiny" / "raw-only"
    b = copied(tiny_exports, tmp_path, "drift")
    put_over(a, b, "onnxruntime")
    with pytest.raises(BadInput, match="arch raw-only.*arch drift"):
        runtime.load(b, runtime="onnxruntime", precision="fp32")


def test_a_random_init_artifact_in_a_trained_export_is_refused(tiny_exports, trained_ts, tmp_path):
    folder, ck = trained_ts
    trained = tmp_path / "exports" / "tiny" / "raw-only"
    shutil.copytree(folder, trained)
    put_over(tiny_exports / "tiny" / "raw-only", trained, take_record=True)     # signed here, for random-init
    with pytest.raises(BadInput, match="signed here for another export .*random-init weights.*trained weights"):
        runtime.load(trained, runtime="torchscript", precision="fp32")
    with pytest.raises(BadInput, match="weights random-init.*weights trained"):
        runtime.load(trained, runtime="torchscript", precision="fp32", allow_code=True)
    ok, why = reusable_export(trained, ck, ("torchscript",), ())     # not kept either: exported again
    assert not ok


def test_bench_refuses_another_exports_code_in_one_line(tiny_exports, tmp_path, capsys):
    from cli_run import run
    b = copied(tiny_exports, tmp_path, "drift")
    put_over(tiny_exports / "tiny" / "raw-only", b, take_record=True)
    assert run("bench", "--preset", "tiny", "--exports", tmp_path / "exports", "--arch", "drift", "--quick",
               "--threads", "1", "--reports", "") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "signed here for another export" in err[0] and "--trust-code" in err[0]


def test_a_signature_of_the_old_scheme_no_longer_verifies_and_run_exports_again(trained_ts, tmp_path):
    folder, ck = trained_ts
    copy = tmp_path / "raw-only"
    shutil.copytree(folder, copy)
    m = manifest(copy)
    ts = rec_of(m)
    v1 = "\n".join(["hmac-sha256/v1", ts["sha256"], "torchscript", "fp32", ts["path"]]).encode()
    ts["signature"] = {"scheme": "hmac-sha256/v1", "key_id": ts["signature"]["key_id"],
                       "mac": hmac.new(load_key(), v1, hashlib.sha256).hexdigest()}    # what v1 signed, valid
    (copy / "manifest.json").write_text(json.dumps(m))
    assert "hmac-sha256/v1" in why_not_made_here(ts, m)
    with pytest.raises(BadInput, match="not made by this installation.*scheme 'hmac-sha256/v1'"):
        runtime.load(copy, runtime="torchscript", precision="fp32")
    assert reusable_export(folder, ck, ("torchscript",), ())[0]           # the v2 export is kept
    ok, why = reusable_export(copy, ck, ("torchscript",), ())             # the v1 one is exported again
    assert not ok and "signature" in why


def test_sign_needs_the_export_it_binds(tiny_exports):
    m = manifest(tiny_exports / "tiny" / "drift")
    ts = {k: v for k, v in rec_of(m).items() if k != "signature"}
    assert sign(ts, {}) is None and sign(ts, {**m, "arch": ""}) is None
    assert sign(ts, m)["mac"] == rec_of(m)["signature"]["mac"]
