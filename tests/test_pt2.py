"""The ``pt2`` format: torch.export + AOTInductor packages, fp32 and PT2E int8-static (tiny preset).

Compiling a package takes ~25-40 s on a 2-core host, so everything that compiles is marked slow
and shares module-scoped packages; the no-compiler and failure paths run without compiling.
"""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch

from drift_edge.errors import BadInput
from drift_edge.backends.pt2 import export as pt2
from drift_edge.parity import tolerance_for, validate_artifact
from drift_edge.models import create_model

SHAPE = (6, 32, 32)
COMPILER_OK, COMPILER_WHY = pt2.pt2_available()
needs_compiler = pytest.mark.skipif(not COMPILER_OK, reason=f"pt2 needs a C++ compiler: {COMPILER_WHY}")


def _model(arch="drift"):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        return create_model(arch, "tiny").eval()


def _meta_json(arch="drift", precision="fp32") -> str:
    return json.dumps({"arch": arch, "preset": "tiny", "precision": precision,
                       "input": {"name": "bands", "shape": ["N", *SHAPE], "dtype": "float32"},
                       "class_names": ["clean", "oil"]}, sort_keys=True)


def _x(n, seed=1):
    return np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, *SHAPE)).astype(np.float32)


def _eager(model, x):
    with torch.no_grad():
        return model(torch.from_numpy(x)).numpy()


@pytest.fixture
def no_compiler():
    """inductor's compiler search list names only a compiler that does not exist (and the
    "install g++ via conda" entry, None, which drift-edge never follows)."""
    from torch._inductor import config
    with config.patch({"cpp.cxx": (None, "no-such-cxx-drift-edge")}):
        yield


# ---------------------------------------------------------------- no compiler, no crash
def test_pt2_unavailable_without_a_compiler_and_says_why(no_compiler):
    ok, why = pt2.pt2_available()
    assert ok is False
    assert "no-such-cxx-drift-edge" in why and "C++ compiler" in why


def test_export_without_a_compiler_is_a_skip_record_and_writes_nothing(no_compiler, monkeypatch, tmp_path):
    called = []
    monkeypatch.setattr(torch._inductor, "aoti_compile_and_package", lambda *a, **k: called.append(1))
    rec = pt2.export_pt2(_model(), tmp_path / "model.pt2", torch.from_numpy(_x(2)), _meta_json())
    assert rec["status"] == "skipped" and rec["runtime"] == "pt2" and rec["precision"] == "fp32"
    assert "C++ compiler" in rec["reason"]
    assert rec["sha256"] is None and not called and not (tmp_path / "model.pt2").exists()


def test_int8_pt2e_without_a_compiler_is_a_skip_record(no_compiler, tmp_path):
    from drift_edge.backends.pt2.int8 import pt2e_static_variant
    x = _x(4)
    rec = pt2e_static_variant(_model(), tmp_path, calib_x=x, eval_x=x, eval_y=np.zeros(4, np.int64),
                              metadata=json.loads(_meta_json()), weights="random-init")
    assert rec["status"] == "skipped" and rec["precision"] == "int8-static" and rec["runtime"] == "pt2"
    assert "C++ compiler" in rec["reason"]
    assert not list(tmp_path.glob("*.pt2"))


@needs_compiler
def test_failed_compile_is_a_failed_record_and_keeps_the_previous_file(monkeypatch, tmp_path):
    path = tmp_path / "model.pt2"
    path.write_bytes(b"previous export")

    def boom(*a, **k):
        raise RuntimeError("C++ compile error: simulated")
    monkeypatch.setattr(torch._inductor, "aoti_compile_and_package", boom)
    rec = pt2.export_pt2(_model(), path, torch.from_numpy(_x(2)), _meta_json())
    assert rec["status"] == "failed" and "simulated" in rec["error"]
    assert path.read_bytes() == b"previous export"
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt2"]      # no temporary left behind


# ---------------------------------------------------------------- fp32 package
@pytest.fixture(scope="module")
def fp32_pkg(tmp_path_factory):
    if not COMPILER_OK:
        pytest.skip(COMPILER_WHY)
    model = _model()
    path = tmp_path_factory.mktemp("pt2") / "model.pt2"
    meta = _meta_json()
    rec = pt2.export_pt2(model, path, torch.from_numpy(_x(2)), meta)
    assert rec.get("status") is None, rec
    return model, path, meta, rec


@pytest.mark.slow
def test_fp32_package_matches_eager_at_batch_1_and_2(fp32_pkg):
    model, path, _, rec = fp32_pkg
    x = _x(6)
    m = pt2.load_pt2(path)
    par = validate_artifact(m, x, _eager(model, x), tolerance_for("tiny"), batches=(1, 2))
    assert par["ok"], par["failures"]
    # the default package is compiled for batch 1; a batch of 2 runs as two batch-1 calls
    assert rec["dynamic_batch"] is False and rec["batch_range"] == [1, 1] and m.batch_range == (1, 1)


@pytest.mark.slow
def test_fp32_record_states_compiler_and_compile_time(fp32_pkg):
    rec = fp32_pkg[3]
    assert rec["runtime"] == "pt2" and rec["precision"] == "fp32" and rec["frozen"] is True
    assert "AOTInductor" in rec["compiler"] and rec["cxx"] and rec["cxx_version"]
    assert rec["compile_s"] > 0 and rec["export_s"] > 0
    assert rec["cpu_isa"]


@pytest.mark.slow
def test_metadata_is_read_from_the_zip_without_loading_the_model(fp32_pkg, monkeypatch):
    _, path, meta, _ = fp32_pkg

    def no_load(*a, **k):
        raise AssertionError("metadata must be readable without loading the package")
    monkeypatch.setattr(torch._inductor, "aoti_load_package", no_load)
    assert pt2.read_pt2_metadata(path) == meta
    with zipfile.ZipFile(path) as z:
        names = [n for n in z.namelist() if n.endswith("/extra/drift_edge.json")]
        assert len(names) == 1 and z.read(names[0]).decode() == meta


@pytest.mark.slow
def test_loaded_package_carries_the_metadata_in_aoti_too(fp32_pkg):
    _, path, meta, _ = fp32_pkg
    m = pt2.load_pt2(path)
    assert m.metadata_json == meta
    assert m._model.get_metadata()[pt2.AOTI_METADATA_KEY] == meta


@pytest.mark.slow
def test_loading_from_verified_bytes_equals_loading_from_the_path(fp32_pkg):
    _, path, _, _ = fp32_pkg
    x = _x(3)
    np.testing.assert_array_equal(pt2.load_pt2(path.read_bytes())(x), pt2.load_pt2(path)(x))


@pytest.mark.slow
def test_threads_are_set_for_the_call_and_the_callers_count_restored(fp32_pkg):
    _, path, _, _ = fp32_pkg
    before = torch.get_num_threads()
    want = 2 if before != 2 else 1
    m = pt2.load_pt2(path, threads=want)
    m(_x(1))
    assert m.info["threads_in_force"] == want
    assert torch.get_num_threads() == before


@pytest.mark.slow
def test_package_records_the_thread_count_it_was_compiled_for(fp32_pkg):
    _, path, _, rec = fp32_pkg
    m = pt2.load_pt2(path)
    assert rec["compiled_for_threads"] == m.compiled_for_threads == m.info["compiled_for_threads"] >= 1
    m(_x(1))
    assert m.info["threads_match_compiled"] == (torch.get_num_threads() == m.compiled_for_threads)


@pytest.mark.slow
def test_wrong_input_shape_is_refused_before_the_compiled_code(fp32_pkg):
    _, path, _, _ = fp32_pkg
    with pytest.raises(ValueError, match="expects"):
        pt2.load_pt2(path)(np.zeros((1, 6, 16, 16), np.float32))


@pytest.mark.slow
def test_package_for_a_missing_cpu_isa_is_refused(fp32_pkg, monkeypatch):
    _, path, _, _ = fp32_pkg
    import drift_edge.backends.pt2.runtime as pt2_runtime
    monkeypatch.setattr(pt2_runtime, "_host_isas", lambda: ["NOT-THIS-ISA"])
    with pytest.raises(ValueError, match="re-export"):
        pt2.load_pt2(path)


@pytest.mark.slow
def test_fp32_package_runs_float_convolutions(fp32_pkg):
    _, path, _, _ = fp32_pkg
    calls = pt2.package_op_census(path)
    assert not any(k.startswith(("_qconv", "_qlinear")) for k in calls), calls
    assert sum(v for k, v in calls.items() if "convolution" in k) == 25, calls


@pytest.mark.slow
@pytest.mark.parametrize("arch", ["drift"])   # drift holds every part the others have (both streams, diff, cat)
def test_a_dynamic_batch_package_runs_batches_1_2_and_7(arch, tmp_path):
    if not COMPILER_OK:
        pytest.skip(COMPILER_WHY)
    model = _model(arch)
    rec = pt2.export_pt2(model, tmp_path / "model.pt2", torch.from_numpy(_x(2)), _meta_json(arch),
                         dynamic_batch=True)
    assert rec.get("status") is None and rec["dynamic_batch"] is True, rec
    m = pt2.load_pt2(tmp_path / "model.pt2")
    assert rec["batch_range"] == [1, pt2.MAX_BATCH] and m.batch_range == (1, pt2.MAX_BATCH)
    x = _x(7)
    par = validate_artifact(m, x, _eager(model, x), tolerance_for("tiny"), batches=(1, 2, 7))
    assert par["ok"], par["failures"]


# ---------------------------------------------------------------- int8 PT2E package
@pytest.fixture(scope="module")
def int8_rec(tmp_path_factory):
    from drift_edge.backends.pt2.quantize import pt2e_available
    from drift_edge.backends.pt2.int8 import pt2e_static_variant
    ok, why = pt2e_available()
    if not ok:
        pytest.skip(why)
    model = _model()
    out = tmp_path_factory.mktemp("pt2e")
    x, ex = _x(16, seed=2), _x(24, seed=3)
    ey = np.random.default_rng(4).integers(0, 2, len(ex))
    rec = pt2e_static_variant(model, out, calib_x=x, eval_x=ex, eval_y=ey, metadata=json.loads(_meta_json()),
                              weights="random-init")
    return model, out, rec


@pytest.mark.isa_sensitive
@pytest.mark.slow
def test_int8_package_runs_and_agrees_with_fp32(int8_rec):
    model, out, rec = int8_rec
    assert rec["status"] == "ok", rec.get("error") or rec.get("traceback")
    assert rec["runtime"] == "pt2" and rec["precision"] == "int8-static"
    m = pt2.load_pt2(out / rec["path"])
    # the recorded agreement is this file's on the fixture's 24 samples, whatever the host's int8 makes of
    # their near-tied random logits (a share of 24 decides nothing: it is judged below on clear samples)
    from drift_edge.backends.torchscript.quantize import run_torch
    ex = _x(24, seed=3)
    assert rec["top1_agreement"] == pytest.approx(float((m(ex).argmax(1) == run_torch(model, ex).argmax(1)).mean()))
    assert rec["logit_cosine"] >= 0.98
    x = _x(256, seed=9)
    assert m.metadata["precision"] == "int8-static"
    assert m.metadata["quantization"]["engine"].startswith("torchao PT2E")
    q, ref = m(x), _eager(model, x)
    assert q.shape == ref.shape and np.isfinite(q).all()
    # random weights give near-tied logits, so a top-1 share on a few samples decides nothing: judge
    # the logits, and top-1 only where fp32 is clear (margin above a tenth of the logit scale)
    cos = (q * ref).sum(1) / (np.linalg.norm(q, axis=1) * np.linalg.norm(ref, axis=1))
    assert cos.mean() >= 0.98
    top2 = np.sort(ref, 1)[:, -2:]
    clear = (top2[:, 1] - top2[:, 0]) > 0.1 * np.abs(ref).mean()
    assert clear.sum() >= 50, "too few clear samples to judge top-1 agreement"
    assert (q.argmax(1) == ref.argmax(1))[clear].mean() >= 0.95


@pytest.mark.isa_sensitive
@pytest.mark.slow
def test_int8_package_lowers_every_conv_and_linear_to_onednn_int8(int8_rec):
    _, _, rec = int8_rec
    assert rec["int8_mac_share"] == 1.0 and rec["float_islands"] == [] and rec["batch_range"] == [1, 1]
    assert rec["int8_compute_calls"] == 27 and rec["float_compute_calls"] == 0, rec["compiled_ops"]
    assert "lowering_note" not in rec


@pytest.mark.slow
def test_int8_record_is_shaped_like_the_other_variants(int8_rec):
    _, _, rec = int8_rec
    for k in ("path", "runtime", "precision", "sha256", "bytes", "status", "int8_mac_share", "op_census",
              "float_islands", "excluded", "accuracy", "f1", "accuracy_delta", "top1_agreement", "logit_cosine",
              "n_samples", "calibration", "n_calib", "host_isa", "reduce_range", "weights", "tolerance"):
        assert k in rec, k
    assert rec["n_calib"] == 16 and rec["excluded"] == [] and rec["accuracy_note"]
    assert rec["versions"]["torch"] == torch.__version__ and rec["versions"]["torchao"]
    assert rec["compile_s"] > 0 and rec["frozen"] is True
    # read once the package has run (before a run the loader cannot say): a regression once recorded None
    assert isinstance(rec["threads_in_force"], int) and rec["threads_in_force"] >= 1


@pytest.mark.slow
def test_int8_cat_shares_quantisation_parameters_and_never_warns(int8_rec):
    from drift_edge.backends.pt2.quantize import CAT_WARNING
    _, _, rec = int8_rec
    assert rec["cat_warning"] is False
    assert not any(CAT_WARNING in w for w in rec.get("warnings", []))
    assert rec["cat_nodes"] and all(c["shared_qparams"] in (True, None) for c in rec["cat_nodes"])


@pytest.fixture
def scripted_evaluator(monkeypatch):
    """The ladder's evaluator made certain: each build is judged on fp32's own arg-max (fp32 is right on
    every sample) with predictions scripted per build, ``wrong[excluded]`` samples flipped; the packages
    are built, compiled and run for real, only their accuracy is not the host's. Without it the climb
    would hang on the host's int8 numerics: on an Ice Lake Xeon (AVX-512 VNNI) both PT2E builds of this
    test dropped 0.00 pts on its 8 samples, the first was kept and no scope was in float."""
    import drift_edge.backends.pt2.int8 as pt2e_mod
    from drift_edge.backends.pt2 import quantize as pt2q
    from drift_edge.retention import retention
    built, wrong = [], {}
    real_build = pt2q.build_package

    def build_package(model, final, excluded, **kw):
        built.append(tuple(excluded))
        return real_build(model, final, excluded, **kw)

    def judged(ref, logits, y_true, num_classes, *, tolerance_pts=None):
        labels = ref.argmax(1)
        pred = labels.copy()
        k = wrong[built[-1]]
        pred[:k] = (pred[:k] + 1) % num_classes
        return retention(ref, np.eye(num_classes)[pred] * 4.0, labels, num_classes, tolerance_pts=tolerance_pts)

    monkeypatch.setattr(pt2q, "build_package", build_package)
    monkeypatch.setattr(pt2e_mod, "retention", judged)
    return built, wrong


@pytest.mark.slow
def test_int8_failing_its_tolerance_is_retried_with_sensitive_scopes_in_float(tmp_path, scripted_evaluator):
    """The rule, forced: the all-int8 build misses its tolerance (16 of 16 samples wrong), so it is
    rebuilt with the sensitive scopes in float (8 of 16 wrong: still beyond, a smaller drop); none
    passes, the smaller drop is kept and its record names the scopes it holds in float."""
    from drift_edge.backends.pt2.quantize import pt2e_available
    from drift_edge.fileio import sha256_file
    from drift_edge.backends.pt2.int8 import pt2e_static_variant
    from drift_edge.quantize.settings import SENSITIVE_SCOPES
    ok, why = pt2e_available()
    if not ok:
        pytest.skip(why)
    built, wrong = scripted_evaluator
    wrong.update({(): 16, SENSITIVE_SCOPES: 8})
    rec = pt2e_static_variant(_model(), tmp_path, calib_x=_x(8, seed=5), eval_x=_x(16, seed=6),
                              eval_y=np.zeros(16, np.int64), metadata=json.loads(_meta_json()), weights="trained",
                              tolerance_pts=1.0)
    assert built == [(), SENSITIVE_SCOPES], rec.get("error")
    first, second = rec["attempts"]
    assert (first["stage"], first["excluded"], second["stage"], second["excluded"]) == (
        "default", [], "named-scopes", list(SENSITIVE_SCOPES))
    assert (first["drop_pts"], second["drop_pts"], second["bought_back_pts"]) == (100.0, 50.0, 50.0)
    assert first["int8_mac_share"] == 1.0 > second["int8_mac_share"] > 0.0
    assert rec["fallback"]["chosen"] == second["label"] and rec["fallback"]["stages"] == ["named-scopes"]
    assert "no attempt within the tolerance" in rec["fallback"]["why"]
    # the kept build is the second: its record, its file, the scopes it holds in float
    assert rec["status"] == "failed-tolerance" and rec["accuracy_delta"] == -0.5
    assert "after keeping enc_r.stem.0, diff, head in float" in rec["failure"]
    assert rec["excluded"] == list(SENSITIVE_SCOPES) and rec["int8_mac_share"] == second["int8_mac_share"]
    assert set(rec["float_island_modules"]) == {"enc_r.stem.0", "diff.conv", "head.0", "head.3"}
    assert pt2.load_pt2(tmp_path / rec["path"]).metadata["quantization"]["excluded"] == list(SENSITIVE_SCOPES)
    assert rec["sha256"] == sha256_file(tmp_path / rec["path"])
    assert sorted(p.name for p in tmp_path.iterdir()) == [rec["path"]]       # no attempt folder left


@pytest.mark.slow
def test_a_package_loads_from_a_private_folder_that_is_removed_even_with_a_missing_tmpdir(int8_rec, monkeypatch,
                                                                                          tmp_path):
    import os
    import tempfile
    _, out, rec = int8_rec
    base = tmp_path / "base"
    base.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(base))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "does-not-exist"))
    m = pt2.load_pt2(out / rec["path"])
    assert m(_x(2, seed=1)).shape == (2, 2)
    assert list(base.iterdir()) == []                                    # the private folder is gone
    assert os.environ["TMPDIR"] == str(tmp_path / "does-not-exist")     # and the caller's TMPDIR is back


@pytest.mark.slow
@pytest.mark.parametrize("member, edit", [
    ("extra/drift_edge.json", lambda raw: raw.replace(b"32, 32", b"64, 64").replace(b"32,32", b"64,64")),
    ("wrapper_metadata.json", lambda raw: raw.replace(b'"drift_edge.batch_range": "1,1"',
                                                      b'"drift_edge.batch_range": "1,8"')),
])
def test_a_package_whose_metadata_files_disagree_with_its_library_is_refused(int8_rec, tmp_path, member, edit):
    """The metadata compiled into the .so is the package's own; the zip's copies are plain files:
    an edited input size or batch range would have predict feed the library what it was not
    compiled for (it does not check shapes)."""
    _, out, rec = int8_rec
    src = out / rec["path"]
    dst = tmp_path / "edited.pt2"
    changed = 0
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_STORED) as zo:
        for info in zi.infolist():
            raw = zi.read(info.filename)
            if info.filename.endswith(member):
                new = edit(raw)
                changed += new != raw
                raw = new
            zo.writestr(info, raw)
    assert changed
    with pytest.raises(BadInput, match="compiled into its library"):
        pt2.load_pt2(dst)
