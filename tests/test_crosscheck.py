"""x86-exported ONNX artifacts checked on another CPU's kernels: ``drift-edge reference`` writes the
bundle on x86, ``drift-edge-deploy crosscheck`` (numpy + onnxruntime only) measures parity, int8
agreement and retention against it and judges them by the project's rule (docs/arm.md)."""
from __future__ import annotations

import ast
import hashlib
import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cli_run import run
from drift_edge.crosscheck import REFERENCE_JSON, REFERENCE_NPZ, validate_results

ROOT = Path(__file__).resolve().parents[1]
#: the modules the slim drift-edge-runtime wheel ships, read from deploy/pyproject.toml (one list)
SLIM = {m.removesuffix(".__init__") for m in
        tomllib.loads((ROOT / "deploy" / "pyproject.toml").read_text())["tool"]["setuptools"]["py-modules"]}
#: what a slim install has besides drift_edge and the standard library
SLIM_THIRD_PARTY = {"numpy", "onnxruntime"}


def deploy(*argv) -> int:
    """``drift-edge-deploy`` on string arguments, its exit code returned."""
    from drift_edge.deploy_cli import main
    return main([str(a) for a in argv])


# ---------------------------------------------------------------- the slim import closure
def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, at module level or inside a function, as absolute names
    (``from . import x`` names ``drift_edge.x`` where that is a module)."""
    pkg = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            out.add(mod)
            for a in node.names:
                sub = ROOT.joinpath(*f"{mod}.{a.name}".split("."))
                if sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file():
                    out.add(f"{mod}.{a.name}")
    return out


@pytest.mark.parametrize("module", [*(f"drift_edge/crosscheck/{m}.py" for m in ("__init__", "bundle", "check", "results")),
                                    "drift_edge/deploy_commands/crosscheck.py"])
def test_the_target_side_imports_only_what_the_slim_install_ships(module):
    bad = []
    for name in sorted(_imports(ROOT / module)):
        top = name.split(".")[0]
        if top == "drift_edge":
            if name not in SLIM and not name.startswith("drift_edge.deploy_commands."):
                bad.append(name)
        elif top not in SLIM_THIRD_PARTY and top not in sys.stdlib_module_names and top != "__future__":
            bad.append(name)
    assert not bad, f"{module} imports {bad}, which the slim drift-edge-runtime install does not ship"


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def exported(tmp_path_factory, trained_raw_only_checkpoint):
    """The session's trained tiny raw-only checkpoint exported with ONNX fp32 + int8-static (48
    held-out samples), and its reference bundle made through the CLI."""
    from drift_edge.export import export_arch
    root = tmp_path_factory.mktemp("crosscheck")
    export_arch("raw-only", "tiny", root / "exports", checkpoint=trained_raw_only_checkpoint, formats=("onnx",),
                quantize="static", progress=False, ort_activation="uint8")
    assert run("reference", "--exports", root / "exports", "--out", root / "ref") == 0
    return root


def _bundle(folder: Path) -> tuple[dict, dict]:
    doc = json.loads((folder / REFERENCE_JSON).read_text())
    with np.load(folder / REFERENCE_NPZ, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    return doc, arrays


def _rebuilt(src: Path, out: Path, change) -> Path:
    """A copy of the bundle at ``src`` with ``change(doc, arrays)`` applied, written as the tool
    writes one (its npz sha256 recorded), the recorded x86 retentions recomputed from its arrays."""
    from drift_edge.crossref import write_bundle
    from drift_edge.retention import compare
    doc, arrays = _bundle(src)
    change(doc, arrays)
    for e in doc["exports"]:
        for a in e["artifacts"]:
            if a["precision"] != "fp32":
                a["retention"] = compare(arrays[e["reference_logits"]], arrays[a["logits"]], arrays[e["y"]],
                                         tolerance_pts=doc["tolerance_pts"]).to_dict()   # no f1: labels may be bad
    doc.pop("npz")
    return write_bundle(out, doc, arrays)


def _int8(doc) -> dict:
    return next(a for a in doc["exports"][0]["artifacts"] if a["precision"] == "int8-static")


def _fp32(doc) -> dict:
    return next(a for a in doc["exports"][0]["artifacts"] if a["precision"] == "fp32")


@pytest.fixture(autouse=True)
def _not_emulated(monkeypatch):
    monkeypatch.setenv("DRIFT_EDGE_EMULATED", "0")     # this x86 host, whatever runs the tests


# ---------------------------------------------------------------- x86: the bundle
@pytest.mark.slow
def test_reference_writes_the_samples_logits_and_x86_retention_of_every_onnx_artifact(exported):
    from drift_edge.heldout import measure_retention
    doc, arrays = _bundle(exported / "ref")
    assert (doc["kind"], doc["schema_version"]) == ("drift-edge reference", 1)
    assert doc["host"]["host_class"] and doc["host"]["cpu_model"]
    assert doc["tolerance_pts"] == 1.0 and "ci-tiny" in doc["tolerance_source"]
    data = (exported / "ref" / REFERENCE_NPZ).read_bytes()
    assert doc["npz"] == {"file": REFERENCE_NPZ, "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    (e,) = doc["exports"]
    assert (e["preset"], e["arch"], e["manifest"]) == ("tiny", "raw-only", "tiny/raw-only/manifest.json")
    n, c = e["n"], len(e["class_names"])
    assert e["parity_n"] == min(32, n)
    assert arrays[e["x"]].dtype == np.float32 and arrays[e["x"]].shape == (n, *e["input_shape"])
    assert arrays[e["y"]].dtype == np.int64 and arrays[e["reference_logits"]].shape == (n, c)
    assert {(a["runtime"], a["precision"]) for a in e["artifacts"]} == {("onnxruntime", "fp32"),
                                                                        ("onnxruntime", "int8-static")}
    assert arrays[_fp32(doc)["logits"]].shape == (e["parity_n"], c)
    assert arrays[_int8(doc)["logits"]].shape == (n, c)
    man = json.loads((exported / "exports" / e["manifest"]).read_text())
    assert {a["sha256"] for a in e["artifacts"]} == {a["sha256"] for a in man["artifacts"]
                                                     if a["runtime"] == "onnxruntime"}
    measured = measure_retention(exported / "exports/tiny/raw-only", "onnxruntime", "int8-static", tolerance_pts=1.0)
    r = _int8(doc)["retention"]
    assert (r["b"], r["c"], r["n"], r["verdict"]) == (measured["b"], measured["c"], measured["n"], measured["verdict"])


@pytest.mark.slow
def test_reference_refuses_a_folder_it_did_not_write_and_replaces_its_own(exported, tmp_path, capsys):
    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "todo.txt").write_text("keep me")
    assert run("reference", "--exports", exported / "exports", "--out", mine) == 2
    assert "not written by drift-edge" in capsys.readouterr().err
    assert (mine / "todo.txt").read_text() == "keep me" and not (mine / REFERENCE_JSON).exists()
    again = tmp_path / "ref"
    shutil.copytree(exported / "ref", again)
    assert run("reference", "--exports", exported / "exports", "--out", again, "--samples", 8,
               "--tolerance-pts", 2) == 0
    doc, _ = _bundle(again)
    assert doc["exports"][0]["n"] == 8 and doc["tolerance_pts"] == 2.0 and doc["tolerance_source"] == "--tolerance-pts"


@pytest.mark.slow
def test_reference_of_random_init_exports_only_is_bad_input(exported, tmp_path, capsys):
    exports = tmp_path / "exports"
    shutil.copytree(exported / "exports", exports)
    man = exports / "tiny/raw-only/manifest.json"
    man.write_text(json.dumps({**json.loads(man.read_text()), "weights": "random-init"}))
    assert run("reference", "--exports", exports, "--out", tmp_path / "ref") == 2
    err = capsys.readouterr().err
    assert "random-init weights" in err and "trained weights" in err.splitlines()[-1]
    assert not (tmp_path / "ref").exists()


# ---------------------------------------------------------------- the target
@pytest.mark.slow
def test_crosscheck_on_the_host_that_made_the_bundle_passes_with_the_same_retention(exported, tmp_path, capsys):
    out = tmp_path / "xc.json"
    assert deploy("crosscheck", "--exports", exported / "exports", "--reference", exported / "ref",
                  "--json", out) == 0
    std = capsys.readouterr()
    assert "model.int8-static.onnx" in std.out and std.err.count("crosscheck tiny/raw-only") == 2
    doc = json.loads(out.read_text())
    assert validate_results(doc) == []
    assert (doc["kind"], doc["passed"], doc["failures"]) == ("drift-edge crosscheck", True, [])
    assert doc["host"]["emulated"] is False and doc["host"]["host_class"]
    ref, _ = _bundle(exported / "ref")
    assert doc["reference"]["sha256"] == ref["npz"]["sha256"]
    rows = {r["precision"]: r for r in doc["rows"]}
    assert rows["fp32"]["parity"]["max_abs_diff"] <= 1e-6 and rows["fp32"]["parity"]["passed"]
    g = rows["int8-static"]["agreement"]
    assert (g["top1_agreement"], g["n_differ"]) == (1.0, 0)
    recorded = _int8(ref)["retention"]
    for key in ("b", "c", "n", "drop_pts", "drop_ci_pts", "verdict"):
        assert rows["int8-static"]["retention_target"][key] == recorded[key]
        assert rows["int8-static"]["retention_reference_host"][key] == recorded[key]
    assert all("not a latency" in r["timing_note"] and "eval_ms_per_sample" not in r for r in doc["rows"])


@pytest.mark.slow
def test_crosscheck_runs_without_torch_onnx_tqdm_or_psutil(exported, tmp_path):
    """What the slim install has: the whole check in a process where those cannot be imported."""
    script = f"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "onnx", "tqdm", "psutil", "matplotlib", "safetensors", "openvino"):
            raise ImportError("not in the slim install: " + name)
sys.meta_path.insert(0, Block())
from drift_edge.deploy_cli import main
code = main(["crosscheck", "--exports", {str(exported / "exports")!r}, "--reference", {str(exported / "ref")!r},
             "--json", {str(tmp_path / "xc.json")!r}])
print(sorted(m for m in sys.modules if m.startswith("drift_edge")))
sys.exit(code)
"""
    pytest.importorskip("drift_edge.deploy_cli")
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    loaded = set(ast.literal_eval(p.stdout.strip().splitlines()[-1]))
    shipped = SLIM | {"drift_edge.outputs"} | {m for m in loaded if m.startswith("drift_edge.deploy_commands.")}
    assert loaded <= shipped, loaded - shipped


def _flip_a_byte(folder: Path) -> None:
    p = folder / REFERENCE_NPZ
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))


def _truncate(folder: Path) -> None:
    p = folder / REFERENCE_NPZ
    p.write_bytes(p.read_bytes()[:-100])


def _edit_json(change):
    def edit(folder: Path) -> None:
        doc = json.loads((folder / REFERENCE_JSON).read_text())
        change(doc)
        (folder / REFERENCE_JSON).write_text(json.dumps(doc))
    return edit


def _rebuild(change):
    def edit(folder: Path) -> None:
        tmp = folder.with_name(folder.name + "-src")
        folder.rename(tmp)
        _rebuilt(tmp, folder, change)
    return edit


def _extra_array(doc, arrays):
    arrays["stowaway"] = np.zeros(3, np.float32)


def _x_as_int32(doc, arrays):
    e = doc["exports"][0]
    arrays[e["x"]] = arrays[e["x"]].astype(np.int32)


def _labels_out_of_range(doc, arrays):
    e = doc["exports"][0]
    arrays[e["y"]] = arrays[e["y"]] + len(e["class_names"])


@pytest.mark.slow
@pytest.mark.parametrize("tamper,needle", [
    (_flip_a_byte, "changed in transit"),
    (_truncate, "truncated or changed in transit"),
    (_edit_json(lambda d: d.update(kind="drift-edge results")), "not a drift-edge reference bundle"),
    (_edit_json(lambda d: d.update(tolerance_pts="1")), "tolerance_pts must be a finite number"),
    (_edit_json(lambda d: d["exports"][0].update(manifest="../../etc/manifest.json")), "plain relative path"),
    (_edit_json(lambda d: d["exports"][0].update(n=d["exports"][0]["n"] - 1)), "n must be"),
    # one sample moved from both-right to b: a consistent table (it still sums to n) that the logits do not give
    (_edit_json(lambda d: _int8(d)["retention"].update(b=_int8(d)["retention"]["b"] + 1,
                                                       both_right=_int8(d)["retention"]["both_right"] - 1)),
     "is not what its logits give"),
    (_edit_json(lambda d: _int8(d)["retention"].update(b=_int8(d)["retention"]["b"] + 1)), "!= n ="),
    (_rebuild(_extra_array), "which reference.json does not name"),
    (_rebuild(_x_as_int32), "expected <f4"),
    (_rebuild(_labels_out_of_range), "lie outside"),
])
def test_a_malformed_or_tampered_bundle_is_refused_in_one_line(exported, tmp_path, capsys, tamper, needle):
    ref = tmp_path / "ref"
    shutil.copytree(exported / "ref", ref)
    tamper(ref)
    out = tmp_path / "xc.json"
    assert deploy("crosscheck", "--exports", exported / "exports", "--reference", ref, "--json", out) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.slow
def test_an_object_array_is_refused_without_unpickling_it(exported, tmp_path):
    from drift_edge.crosscheck import read_bundle
    from drift_edge.errors import BadInput
    doc, arrays = _bundle(exported / "ref")
    e = doc["exports"][0]
    arrays[e["y"]] = np.array([object()] * e["n"], dtype=object)
    import io
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    ref = tmp_path / "ref"
    ref.mkdir()
    (ref / REFERENCE_NPZ).write_bytes(buf.getvalue())
    doc["npz"].update(sha256=hashlib.sha256(buf.getvalue()).hexdigest(), bytes=len(buf.getvalue()))
    (ref / REFERENCE_JSON).write_text(json.dumps(doc))
    with pytest.raises(BadInput, match="without pickle"):
        read_bundle(ref)


@pytest.mark.slow
def test_an_artifact_exported_again_since_the_reference_is_refused(exported, tmp_path, capsys):
    exports = tmp_path / "exports"
    shutil.copytree(exported / "exports", exports)
    folder = exports / "tiny/raw-only"
    man = json.loads((folder / "manifest.json").read_text())
    rec = next(a for a in man["artifacts"] if a["precision"] == "int8-static")
    data = (folder / rec["path"]).read_bytes() + b"\0"        # another file, recorded as the export records one
    (folder / rec["path"]).write_bytes(data)
    rec.update(sha256=hashlib.sha256(data).hexdigest(), bytes=len(data))
    (folder / "manifest.json").write_text(json.dumps(man))
    out = tmp_path / "xc.json"
    assert deploy("crosscheck", "--exports", exports, "--reference", exported / "ref", "--json", out) == 2
    assert "exported again since the reference was made" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_fp32_logits_off_x86_beyond_the_tolerance_fail_and_the_json_is_written(exported, tmp_path, capsys):
    def perturb(doc, arrays):
        arrays[_fp32(doc)["logits"]] = arrays[_fp32(doc)["logits"]] + np.float32(1e-2)
    ref = _rebuilt(exported / "ref", tmp_path / "ref", perturb)
    out = tmp_path / "xc.json"
    assert deploy("crosscheck", "--exports", exported / "exports", "--reference", ref, "--json", out) == 1
    assert "fp32 logits differ from x86's" in capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["passed"] is False and len(doc["failures"]) == 1 and "tolerance 0.0001" in doc["failures"][0]
    fp32 = next(r for r in doc["rows"] if r["precision"] == "fp32")
    assert fp32["parity"]["passed"] is False and fp32["parity"]["max_abs_diff"] > 1e-3
    assert deploy("crosscheck", "--exports", exported / "exports", "--reference", ref, "--json", out,
                  "--fp32-atol", 0.1) == 0                      # the tolerance is the option's


@pytest.mark.slow
def test_a_significant_drop_on_the_target_fails_by_the_retention_rule(exported, tmp_path, capsys):
    """Forced, whatever this host's numerics: labels every int8 prediction misses, and an fp32
    reference that gets all of them right."""
    def force(doc, arrays):
        e = doc["exports"][0]
        c = len(e["class_names"])
        y = ((arrays[_int8(doc)["logits"]].argmax(1) + 1) % c).astype(np.int64)
        arrays[e["y"]] = y
        arrays[e["reference_logits"]] = (10 * np.eye(c, dtype=np.float32)[y]).astype(np.float32)
    ref = _rebuilt(exported / "ref", tmp_path / "ref", force)
    out = tmp_path / "xc.json"
    assert deploy("crosscheck", "--exports", exported / "exports", "--reference", ref, "--json", out) == 1
    assert "accuracy retention on this host's kernels failed" in capsys.readouterr().err
    doc = json.loads(out.read_text())
    row = next(r for r in doc["rows"] if r["precision"] == "int8-static")
    assert row["retention_target"]["verdict"] == "failed-tolerance" and row["agreement"]["passed"]
    assert row["retention_reference_host"]["verdict"] == "failed-tolerance"     # the same rule, the same samples
    assert len(doc["failures"]) == 1


@pytest.mark.slow
def test_an_emulated_host_says_so_and_no_latency_is_recorded_or_reported(exported, tmp_path, monkeypatch, capsys):
    from drift_edge.report import build_report
    from builders import bench_for
    monkeypatch.setenv("DRIFT_EDGE_EMULATED", "1")
    out = tmp_path / "xc.json"
    assert deploy("crosscheck", "--exports", exported / "exports", "--reference", exported / "ref",
                  "--json", out, "--samples", 10, "--threads", 1) == 0
    assert "emulated (qemu-user)" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["host"]["emulated"] is True and doc["emulation"]["emulated"] is True
    assert doc["timing_note"] == "emulated (qemu-user): not a latency"
    assert {r["n"] for r in doc["rows"]} == {10}                          # the prefix, fp32 parity included
    assert all(r["timing_note"] == doc["timing_note"] and not any("ms" in k for k in r) for r in doc["rows"])
    assert {r["retention_reference_host"]["n"] for r in doc["rows"] if r["agreement"]} == {10}
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(bench_for(exported / "exports", arch="raw-only")))
    md = (build_report([bench], exported / "exports", tmp_path / "reports", "emu", crosscheck=out)
          / "report.md").read_text()
    section = md[md.index("## On the Arm target"):]
    section = section[:section.index("\n## ", 4)]
    assert "emulated (qemu-user): correctness only" in section and "**Checked on this CPU's kernels**" in section
    assert " ms" not in section


@pytest.mark.slow
def test_more_samples_than_the_bundle_holds_is_bad_input(exported, tmp_path, capsys):
    assert deploy("crosscheck", "--exports", exported / "exports", "--reference", exported / "ref",
                  "--json", tmp_path / "xc.json", "--samples", 100000) == 2
    assert "the bundle holds" in capsys.readouterr().err
