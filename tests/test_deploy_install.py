"""The slim deploy distribution, ``drift-edge-runtime`` (deploy/pyproject.toml, docs/deploy.md): its
wheel holds exactly the modules it lists; installed alone, it names the host and predicts with numpy
and ONNX Runtime, importing none of the full toolkit's libraries, and agrees with the full toolkit's
``runtime.load``; ``drift-edge-deploy`` keeps ``drift-edge``'s exit codes; and every drift_edge
module a shipped module imports is shipped too.

The wheel is built from a copy of the checkout (nothing is written into it) with
``pip wheel --no-deps --no-build-isolation --no-index``: no network. Where the crosscheck modules
are absent (they came in a change of their own), the copy's pyproject lists the others only and
the crosscheck test is skipped."""
from __future__ import annotations

import ast
import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

try:
    import tomllib
except ImportError:                  # Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]
DEPLOY = REPO / "deploy"
#: the crosscheck library and subcommand, listed in deploy/pyproject.toml (docs/arm.md)
#: the full toolkit's libraries: the deploy install must not even try to import one
BLOCKED = ("torch", "onnx", "onnxscript", "openvino", "nncf", "safetensors", "fvcore", "matplotlib", "tifffile",
           "torchao", "executorch", "tqdm", "psutil")
#: blocked libraries a shipped module may try, because it works without them
OPTIONAL = {"psutil": "hostinfo.core_counts reads physical cores from psutil where installed, else os.cpu_count"}
#: drift_edge modules that shipped modules name but the wheel does not ship, each reached only
#: behind a runtime check; keep this short
FULL_TOOLKIT_ONLY = {
    "drift_edge.commands": "cli.main's default subcommand package, the drift-edge program's; drift-edge-deploy "
                           "passes drift_edge.deploy_commands",
    **{f"drift_edge.backends.{rt}.session": "imported by backends.registry.get only for an artifact of that "
                                            "runtime; predict says the slim install lacks it (exit 2)"
       for rt in ("torch_eager", "torchscript", "openvino", "pt2", "executorch")},
}


def listed_modules() -> list[str]:
    """deploy/pyproject.toml's ``py-modules``: what the wheel ships."""
    doc = tomllib.loads((DEPLOY / "pyproject.toml").read_text(encoding="utf-8"))
    return list(doc["tool"]["setuptools"]["py-modules"])


def import_name(module: str) -> str:
    return module.removesuffix(".__init__")


def module_file(name: str, root: Path = REPO) -> Path | None:
    """The source file of drift_edge module or package ``name`` under ``root``, None if none."""
    base = root.joinpath(*name.split("."))
    for f in (base / "__init__.py", base.with_suffix(".py")):
        if f.is_file():
            return f
    return None


# ---------------------------------------------------------------- closure (no wheel needed)
def drift_edge_targets(source: str, module: str) -> set[str]:
    """Every drift_edge module that ``source`` (the text of ``module``, a py-modules name) may
    import: ``import`` and ``from`` statements anywhere (module level, functions, TYPE_CHECKING
    blocks), relative ones resolved; ``from pkg import name`` counts as ``pkg.name`` where that is a
    module, else ``pkg``; and string constants naming a drift_edge module (what
    ``importlib.import_module`` is handed)."""
    package = import_name(module) if module.endswith(".__init__") else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            parts = package.split(".")
            base = ".".join(parts[: len(parts) - node.level + 1] + [node.module or ""]).strip(".") if node.level \
                else node.module
            for a in node.names:
                sub = f"{base}.{a.name}"
                found.add(sub if module_file(sub) is not None else base)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and re.fullmatch(r"drift_edge(\.\w+)+", node.value) and module_file(node.value) is not None:
            found.add(node.value)
    return {t for t in found if t == "drift_edge" or t.startswith("drift_edge.")}


def unshipped_imports(shipped: list[str]) -> dict[str, list[str]]:
    """Importing module -> the drift_edge modules it may import that are neither shipped nor in
    :data:`FULL_TOOLKIT_ONLY`."""
    names = {import_name(m) for m in shipped}
    out = {}
    for m in shipped:
        f = module_file(import_name(m))
        bad = sorted(t for t in drift_edge_targets(f.read_text(encoding="utf-8"), m)
                     if t not in names and t not in FULL_TOOLKIT_ONLY)
        if bad:
            out[m] = bad
    return out


def test_every_drift_edge_module_a_shipped_module_imports_is_shipped():
    assert unshipped_imports(listed_modules()) == {}, (
        "a module of the drift-edge-runtime wheel imports a drift_edge module the wheel does not ship: add it to "
        "deploy/pyproject.toml's py-modules (if it needs no torch) or import it only behind a runtime check and "
        "list it in FULL_TOOLKIT_ONLY")


def test_the_closure_check_sees_imports_inside_functions_and_relative_ones():
    src = ("from ..errors import BadInput\nfrom . import _args\n"
           "def f():\n    from ..commands._common import add_json\n    import drift_edge.models\n")
    assert drift_edge_targets(src, "drift_edge.deploy_commands.host") == {
        "drift_edge.errors", "drift_edge.deploy_commands._args", "drift_edge.commands._common", "drift_edge.models"}


def test_every_builtin_backend_is_shipped_or_full_toolkit_only():
    from drift_edge import catalog
    names = {import_name(m) for m in listed_modules()}
    assert [i.module for i in catalog.infos() if i.builtin and i.module not in names | set(FULL_TOOLKIT_ONLY)] == []
    assert "drift_edge.backends.onnxruntime.session" in names


def test_the_listed_modules_exist_and_each_package_lists_its_init():
    missing = [m for m in listed_modules() if module_file(import_name(m)) is None]
    assert missing == []
    names = {import_name(m) for m in listed_modules()}
    packages = {n.rpartition(".")[0] for n in names if "." in n}
    assert sorted(p for p in packages if p not in names) == [], "list each package's __init__ in py-modules"


def test_what_a_build_leaves_in_the_checkout_is_ignored_by_git():
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    for junk in ("deploy/build/lib/drift_edge/runtime.py", "drift_edge_runtime.egg-info/PKG-INFO",
                 "deploy/drift_edge_runtime.egg-info/PKG-INFO"):
        r = subprocess.run(["git", "check-ignore", "-q", junk], cwd=REPO)
        assert r.returncode == 0, f"{junk} would be left untracked by a wheel build; .gitignore it"


# ---------------------------------------------------------------- the deploy CLI (this environment)
def deploy(*argv) -> int:
    from drift_edge.deploy_cli import main
    return main([str(a) for a in argv])


@pytest.fixture
def drift(tiny_exports):
    return tiny_exports / "tiny" / "drift"


def samples(n: int = 5, bands: int = 6, size: int = 32, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((n, bands, size, size), dtype=np.float32)


def test_deploy_help_lists_its_subcommands(capsys):
    assert deploy("--help") == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: drift-edge-deploy")
    listed = re.findall(r"^ {4}(\S+)", out, re.M)       # argparse indents each subcommand by four spaces
    assert listed == ["host", "predict", "crosscheck"], out
    assert deploy() == 2


def _nan(path):
    x = samples()
    x[1, 2, 3, 4] = np.nan
    np.save(path, x)


@pytest.mark.parametrize("case,make,needle", [
    ("missing input", None, "no such file"),
    ("wrong band count", lambda p: np.save(p, samples(bands=5)), "expected 6 bands"),
    ("NaN", _nan, "NaN/Inf"),
    ("integer DN", lambda p: np.save(p, (samples() * 65535).astype(np.uint16)), "expected float reflectance"),
    ("pickled objects", lambda p: np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True),
     "not a .npy array"),
    ("a folder", lambda p: p.mkdir(), "not a regular file"),
])
def test_predict_refuses_a_bad_input_with_exit_2_and_one_line(case, make, needle, drift, tmp_path, capsys):
    x = tmp_path / "x.npy"
    if make is not None:
        make(x)
    assert deploy("predict", drift, "--input", x) == 2, case
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and str(x) in err, err


@pytest.mark.parametrize("argv,needle", [
    (["predict", "{tmp}/no-such-export", "--input", "{x}"], "does not exist"),
    (["predict", "{drift}", "--input", "{x}", "--threads", "0"], "--threads"),
    (["predict", "{drift}"], "--input"),
    (["predict", "{drift}", "--input", "{x}", "--precision", "bf16"], "no usable artifact"),
    (["predict", "{drift}/model.xml", "--input", "{x}"], "is a openvino artifact, not onnxruntime"),
])
def test_predict_refuses_a_bad_flag_with_exit_2_and_one_line(argv, needle, drift, tmp_path, capsys):
    x = tmp_path / "x.npy"
    np.save(x, samples())
    argv = [a.format(tmp=tmp_path, x=x, drift=drift) for a in argv]
    assert deploy(*argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_predict_prints_one_line_per_sample_and_writes_the_json(drift, tmp_path, capsys):
    from drift_edge import hostinfo
    from drift_edge.fileio import sha256_file
    x = tmp_path / "x.npy"
    np.save(x, samples(n=3))
    out = tmp_path / "p.json"
    assert deploy("predict", drift, "--precision", "int8-static", "--input", x, "--json", out) == 0
    text = capsys.readouterr()
    doc = json.loads(out.read_text())
    assert doc["schema_version"] == 1 and doc["host"]["host_class"] == hostinfo.host_class()
    art = doc["artifact"]
    assert (art["runtime"], art["precision"], art["verified"], art["weights"]) == (
        "onnxruntime", "int8-static", True, "random-init")
    assert art["sha256"] == sha256_file(art["path"])
    assert [p["index"] for p in doc["predictions"]] == [0, 1, 2]
    for p in doc["predictions"]:
        assert set(p) == {"index", "class", "class_index", "probability"} and 0 <= p["probability"] <= 1
        assert re.search(rf"^\s*{p['index']}\s+{p['class']}\s+{p['probability']:.4f}$", text.out, re.M)
    assert "RANDOM-INIT" in text.err


def test_host_names_the_class_and_says_an_emulated_hosts_times_are_not_latencies(tmp_path, capsys, monkeypatch):
    from drift_edge import hostinfo
    monkeypatch.setenv(hostinfo.EMULATED_ENV, "1")
    out = tmp_path / "h.json"
    assert deploy("host", "--json", out) == 0
    text = capsys.readouterr().out
    assert f"host class  {hostinfo.host_class()}:" in text
    assert re.search(r"^emulated\s+yes \(qemu-user\): .*not a latency", text, re.M), text
    doc = json.loads(out.read_text())
    assert doc["emulated"] is True and doc["host_class"] == hostinfo.host_class()
    assert doc["versions"]["onnxruntime"]


def test_a_bug_in_a_deploy_command_exits_3_with_the_traceback(monkeypatch, capsys):
    from drift_edge import hostinfo

    def broken():
        raise RuntimeError("boom")
    monkeypatch.setattr(hostinfo, "host_info", broken)
    assert deploy("host") == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and "drift-edge-deploy host: internal error (RuntimeError: boom)" in err


# ---------------------------------------------------------------- the wheel, installed alone
@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The drift-edge-runtime wheel, built from a copy of the checkout (deploy/ and drift_edge/)."""
    src = tmp_path_factory.mktemp("deploy-src")
    shutil.copytree(REPO / "drift_edge", src / "drift_edge", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copytree(DEPLOY, src / "deploy", ignore=shutil.ignore_patterns("build", "*.egg-info"))
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                        "--quiet", "./deploy", "-w", str(out)], cwd=src, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    (whl,) = out.glob("drift_edge_runtime-*.whl")
    return whl


@pytest.fixture(scope="module")
def unpacked(wheel, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("site")
    with zipfile.ZipFile(wheel) as z:
        z.extractall(root)
    return root


@pytest.mark.slow
def test_the_wheel_holds_exactly_the_listed_modules(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    files = sorted(n for n in names if ".dist-info/" not in n)
    assert files == sorted(m.replace(".", "/") + ".py" for m in listed_modules())


@pytest.mark.slow
def test_the_wheel_requires_numpy_and_onnxruntime_only_and_installs_drift_edge_deploy(wheel):
    from drift_edge import __version__
    with zipfile.ZipFile(wheel) as z:
        dist = next(n.split("/")[0] for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        meta = z.read(f"{dist}/METADATA").decode()
        entry = z.read(f"{dist}/entry_points.txt").decode()
        tag = z.read(f"{dist}/WHEEL").decode()
    assert re.search(r"^Name: drift-edge-runtime$", meta, re.M)
    assert re.search(rf"^Version: {re.escape(__version__)}$", meta, re.M)
    assert re.findall(r"^Requires-Dist: (.*)$", meta, re.M) == ["numpy>=1.24", "onnxruntime>=1.18"]
    assert re.search(r"^Requires-Python: >=3\.10$", meta, re.M)
    assert re.search(r"^drift-edge-deploy = drift_edge\.deploy_cli:main$", entry, re.M)
    assert re.search(r"^Tag: py3-none-any$", tag, re.M), "a pure wheel: one file for x86 and aarch64"


#: what runs in the subprocess: the unpacked wheel first on sys.path, a finder that refuses the
#: full toolkit's libraries and any drift_edge module the wheel does not hold (the checkout's editable
#: install would otherwise supply it), every attempt recorded
_SLIM = r'''
import contextlib, importlib, importlib.machinery, io, json, os, sys
site, blocked, runs, modules, out = sys.argv[1], set(json.loads(sys.argv[2])), json.loads(sys.argv[3]), \
    json.loads(sys.argv[4]), sys.argv[5]
attempts = []

class Slim:
    def find_spec(self, name, path=None, target=None):
        top = name.partition(".")[0]
        if top in blocked:
            attempts.append(name)
            raise ModuleNotFoundError(f"blocked in the deploy test: {name}", name=name)
        if top != "drift_edge":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path if path is not None else [site])
        if spec is None or not str(spec.origin).startswith(site + os.sep):
            attempts.append(name)
            raise ModuleNotFoundError(f"No module named {name!r} (not in the wheel)", name=name)
        return spec

sys.meta_path.insert(0, Slim())
sys.path.insert(0, site)
import drift_edge.deploy_cli
results = []
for argv in runs:
    before, o, e = len(attempts), io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        rc = drift_edge.deploy_cli.main(argv)
    results.append({"argv": argv, "rc": rc, "out": o.getvalue(), "err": e.getvalue(), "attempts": attempts[before:]})
before, failed = len(attempts), {}
for m in modules:
    try:
        importlib.import_module(m)
    except Exception as ex:
        failed[m] = f"{type(ex).__name__}: {ex}"
loaded = {n: getattr(m, "__file__", None) for n, m in sys.modules.items() if n.partition(".")[0] == "drift_edge"}
with open(out, "w") as f:
    json.dump({"file": drift_edge.__file__, "runs": results, "import_failures": failed,
               "import_attempts": attempts[before:], "loaded": loaded,
               "heavy_loaded": sorted(set(blocked) & set(sys.modules))}, f)
'''


@pytest.fixture(scope="module")
def slim(unpacked, tiny_exports, tmp_path_factory):
    """Run host and predict (fp32 from the export folder, int8 from its file; ONNX Runtime is the
    one runtime shipped, so an OpenVINO and a TorchScript artifact of the same export are refused)
    in a subprocess that sees only the wheel's drift_edge; then import every shipped module."""
    drift = tiny_exports / "tiny" / "drift"
    tmp = tmp_path_factory.mktemp("slim")
    x = tmp / "x.npy"
    np.save(x, samples(n=7))
    runs = {
        "host": ["host", "--json", str(tmp / "host.json")],
        "fp32": ["predict", str(drift), "--input", str(x), "--threads", "1", "--json", str(tmp / "fp32.json")],
        "int8": ["predict", str(drift / "model.int8-static.onnx"), "--input", str(x), "--threads", "1",
                 "--json", str(tmp / "int8.json")],
        "openvino": ["predict", str(drift), "--runtime", "openvino", "--input", str(x)],
        "torchscript": ["predict", str(drift), "--runtime", "torchscript", "--input", str(x)],
    }
    bare = tmp / "bare"
    bare.mkdir()
    shutil.copy2(drift / "model.int8-static.onnx", bare / "model.onnx")   # no manifest beside it
    runs["bare"] = ["predict", str(bare / "model.onnx"), "--input", str(x)]
    runs["crosscheck --help"] = ["crosscheck", "--help"]
    report = tmp / "report.json"
    r = subprocess.run([sys.executable, "-I", "-c", _SLIM, str(unpacked), json.dumps(BLOCKED),
                        json.dumps(list(runs.values())), json.dumps([import_name(m) for m in listed_modules()]),
                        str(report)], cwd=tmp, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(report.read_text())
    doc["runs"] = dict(zip(runs, doc["runs"]))
    return {"doc": doc, "site": unpacked, "tmp": tmp, "x": x, "drift": drift}


def _allowed(attempts) -> list[str]:
    return [a for a in attempts if a.partition(".")[0] not in OPTIONAL]


@pytest.mark.slow
def test_the_deploy_install_names_the_host_and_predicts_with_no_full_toolkit_import(slim):
    doc = slim["doc"]
    assert Path(doc["file"]).is_relative_to(slim["site"]), "the checkout's drift_edge was imported, not the wheel's"
    assert all(f is None or Path(f).is_relative_to(slim["site"]) for f in doc["loaded"].values())
    for name in ("host", "fp32", "int8"):
        run = doc["runs"][name]
        assert run["rc"] == 0, f"{name}: {run['err']}"
        assert _allowed(run["attempts"]) == [], f"{name} tried to import {run['attempts']}"
    assert doc["heavy_loaded"] == []


@pytest.mark.slow
def test_every_shipped_module_imports_in_the_deploy_install(slim):
    doc = slim["doc"]
    assert doc["import_failures"] == {}
    assert _allowed(doc["import_attempts"]) == []


@pytest.mark.slow
@pytest.mark.parametrize("variant,precision", [("fp32", "fp32"), ("int8", "int8-static")])
def test_the_deploy_install_predicts_what_the_full_toolkit_predicts(slim, variant, precision):
    from drift_edge import hostinfo
    from drift_edge.runtime import load
    doc = json.loads((slim["tmp"] / f"{variant}.json").read_text())
    assert (doc["artifact"]["precision"], doc["artifact"]["verified"]) == (precision, True)
    assert doc["host"]["host_class"] == hostinfo.host_class()
    pred = load(slim["drift"], runtime="onnxruntime", precision=precision, threads=1).predict(np.load(slim["x"]))
    assert [p["class_index"] for p in doc["predictions"]] == pred.indices.tolist()
    assert [p["class"] for p in doc["predictions"]] == pred.labels
    got = np.array([p["probability"] for p in doc["predictions"]])
    assert np.allclose(got, pred.probabilities[np.arange(len(got)), pred.indices], atol=1e-6)
    host = json.loads((slim["tmp"] / "host.json").read_text())
    assert host["host_class"] == hostinfo.host_class() and host["versions"]["onnxruntime"]


@pytest.mark.slow
@pytest.mark.parametrize("runtime", ["openvino", "torchscript"])
def test_an_artifact_of_a_runtime_the_wheel_lacks_is_refused_in_one_line(slim, runtime):
    run = slim["doc"]["runs"][runtime]
    err = run["err"].strip()
    assert run["rc"] == 2 and len(err.splitlines()) == 1, err
    assert f"drift_edge.backends.{runtime}" in err and "drift-edge-runtime runs ONNX Runtime artifacts only" in err
    assert [a.partition(".")[0] for a in _allowed(run["attempts"])] == ["drift_edge"], run["attempts"]


@pytest.mark.slow
def test_a_bare_onnx_file_without_its_export_folder_is_refused_saying_what_it_needs(slim):
    """Reading a file's own metadata and external-data references needs onnx, which the slim install
    lacks: exit 2 naming the two ways out, not "corrupt" (an ImportError read as a bad file)."""
    run = slim["doc"]["runs"]["bare"]
    err = run["err"].strip()
    assert run["rc"] == 2 and len(err.splitlines()) == 1, err
    assert "needs the onnx package" in err and "manifest.json" in err and "corrupt" not in err


@pytest.mark.slow
def test_crosscheck_is_a_deploy_subcommand_of_the_wheel(slim):
    run = slim["doc"]["runs"]["crosscheck --help"]
    assert run["rc"] == 0 and "--reference" in run["out"], run["err"]
    assert _allowed(run["attempts"]) == []
