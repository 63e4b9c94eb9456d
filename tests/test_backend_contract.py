"""The backend contract (#38): one suite over every artifact runtime of the catalog, the fake plugin
(tests/plugins/fake_backend.py) included, so a new backend's checklist is executable. For each:

- its Builder verbs exist (``export_fp32``, ``read_metadata``, ``file_session``, ``int8`` or
  ``int8 = None``), and int8 is offered exactly where the catalog says it deploys an int8 precision;
- ``export_fp32`` writes the catalog's fp32 file name, whose embedded metadata reads back unchanged;
- the file session (what export validation runs) has the options of the deploy session
  (``registry.open_session``): the same threads in force and the same logits;
- a tampered file is refused by the deploy session (the bytes loaded are the bytes hashed);
- where the runtime is absent on this host, the export gives a skipped record with its reason and
  no file, which the manifest accepts as skipped;
- the int8 records, wherever int8 is offered, carry their census (slow: a real int8 build).

Tiny preset, random-init raw-only weights, a handful of inputs; the .pt2 cases compile C++ and
the int8 cases quantise, so they are marked slow."""
from __future__ import annotations

import importlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from drift_edge import catalog
from drift_edge.artifacts import Artifact
from drift_edge.fileio import sha256_file
from drift_edge.backends import registry
from drift_edge.backends.base import ExportJob
from drift_edge.errors import BadInput
from drift_edge.records import ArtifactRecord, FileRef

PLUGINS = Path(__file__).parent / "plugins"
FAKE = "fakert"
#: what compiles or quantises for real: a minute or more on two cores
SLOW = {"pt2"}


def _params(extra_slow=()):
    return [pytest.param(rt, marks=pytest.mark.slow) if rt in SLOW or rt in extra_slow else rt
            for rt in (*catalog.BUILTIN_ARTIFACT_RUNTIMES, FAKE)]


@pytest.fixture(autouse=True)
def _fake_plugin(monkeypatch):
    """The fake plugin registered for the test (and removed after it), as DRIFT_EDGE_BACKENDS would."""
    monkeypatch.syspath_prepend(str(PLUGINS))
    mod = importlib.import_module("fake_backend")
    monkeypatch.setitem(catalog._INFOS, FAKE, mod.BACKEND)


@pytest.fixture(scope="module")
def job(tmp_path_factory) -> ExportJob:
    from drift_edge.export.manifest import metadata_json, model_metadata
    from drift_edge.parity import edge_cases, tolerance_for
    from drift_edge.models import create_model
    torch.manual_seed(0)
    model = create_model("raw-only", "tiny").eval()
    cfg = model.config
    cases, names = edge_cases(cfg.n_bands, cfg.input_size)
    x = np.concatenate([cases, np.random.default_rng(0).uniform(0, 1, (8, cfg.n_bands, *cfg.input_size))]).astype(np.float32)
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()
    meta = {**model_metadata(model, weights="random-init"), "precision": "fp32"}
    return ExportJob(arch="raw-only", preset="tiny", stage=tmp_path_factory.mktemp("contract-stage"), model=model,
                     example=torch.from_numpy(x[:2].copy()), metadata=meta, metadata_json=metadata_json(meta),
                     weights="random-init", val_x=x, val_ref=ref, val_names=names + [f"test[{i}]" for i in range(8)],
                     n_cases=len(cases), eval_y=np.zeros(8, np.int64), num_classes=cfg.num_classes,
                     tolerance=tolerance_for("tiny"),
                     calib_x=x[len(cases):], calib_y=np.zeros(8, np.int64), modes=("static",),
                     formats=tuple(i.format for i in catalog.infos() if i.format), progress=False,
                     say=lambda msg: None)


_BUILT: dict[str, dict] = {}


def _builder(rt: str):
    return importlib.import_module(catalog.info(rt).build_module)


def _exported(job: ExportJob, rt: str) -> tuple[dict, Path]:
    """``rt``'s fp32 export in the job's stage (the formats it is built from first), once per module."""
    info = catalog.info(rt)
    for need in (*info.requires, *info.int8_requires):
        if need != info.format:
            _exported(job, catalog.runtime_of_format(need))
    path = job.stage / info.artifacts["fp32"]
    if rt not in _BUILT:
        rec = dict(_builder(rt).export_fp32(job, path) or {})
        _BUILT[rt] = {"path": path.name, "runtime": rt, "precision": "fp32", **rec}
    return _BUILT[rt], path


def _present(job, rt) -> tuple[dict, Path]:
    rec, path = _exported(job, rt)
    if rec.get("status") == "skipped":
        pytest.skip(f"{rt} is absent on this host: {rec.get('reason')}")
    assert rec.get("status") != "failed", rec.get("error")
    return rec, path


def _artifact(path: Path, rt: str, sha256: str, size: int) -> Artifact:
    """``path`` as a verified fp32 artifact of a manifest would be: its record, hash and companions."""
    bin_ = path.with_suffix(".bin")
    comps = (bin_,) if bin_.is_file() else ()
    rec = ArtifactRecord(path=path.name, runtime=rt, precision="fp32", sha256=sha256, bytes=size,
                         companions=tuple(FileRef(c.name, sha256_file(c), c.stat().st_size) for c in comps))
    return Artifact(path.resolve(), rt, "fp32", True, rec, sha256=sha256, companions=comps)


@pytest.mark.parametrize("rt", _params())
def test_the_builder_verbs_exist_and_int8_is_offered_where_it_deploys(rt):
    info = catalog.info(rt)
    b = _builder(rt)
    for verb in ("export_fp32", "read_metadata", "file_session"):
        assert callable(getattr(b, verb, None)), f"{info.build_module} has no {verb}"
    assert hasattr(b, "int8"), f"{info.build_module}: int8 must be a function or None"
    offers_int8 = b.int8 is not None
    assert offers_int8 == any(p.startswith("int8") for p in info.precisions), rt
    assert info.format and info.artifacts.get("fp32"), rt
    assert Path(info.artifacts["fp32"]).suffix in info.suffixes, rt
    assert info.label and info.marker and set(info.colors) >= {"fp32"} | ({*info.precisions} - {"fp32"}) or rt == FAKE


@pytest.mark.parametrize("rt", _params())
def test_export_writes_the_catalogs_file_and_its_metadata_reads_back(job, rt):
    rec, path = _present(job, rt)
    assert path.is_file() and path.name == catalog.info(rt).artifacts["fp32"]
    embedded = json.loads(_builder(rt).read_metadata(path))
    # every key the export embedded reads back unchanged (a backend may add a block of its own)
    assert {k: embedded.get(k) for k in job.metadata} == json.loads(job.metadata_json)


@pytest.mark.parametrize("rt", _params())
def test_the_file_session_has_the_deploy_sessions_options(job, rt):
    _, path = _present(job, rt)
    x = job.val_x[:1]
    mine = _builder(rt).file_session(path, threads=2)
    deployed = registry.open_session(_artifact(path, rt, sha256_file(path), path.stat().st_size), threads=2)
    assert mine.info.get("threads_in_force") == deployed.info.get("threads_in_force")
    if "execution_precision" in mine.info:
        assert mine.info["execution_precision"] == deployed.info.get("execution_precision")
    np.testing.assert_allclose(mine.run(x), deployed.run(x), rtol=0, atol=1e-6)


@pytest.mark.parametrize("rt", _params())
def test_a_tampered_file_is_refused(job, rt, tmp_path):
    _, path = _present(job, rt)
    copy = tmp_path / path.name
    shutil.copyfile(path, copy)
    if path.with_suffix(".bin").is_file():
        shutil.copyfile(path.with_suffix(".bin"), copy.with_suffix(".bin"))
    sha, size = sha256_file(copy), copy.stat().st_size
    data = bytearray(copy.read_bytes())
    data[len(data) // 2] ^= 0xFF
    copy.write_bytes(bytes(data))
    with pytest.raises(BadInput):
        registry.open_session(_artifact(copy, rt, sha, size))


@pytest.mark.parametrize("rt", _params())
def test_an_absent_runtime_gives_a_skipped_record(job, rt):
    rec, path = _exported(job, rt)
    if rec.get("status") != "skipped":
        pytest.skip(f"{rt} is present on this host")
    assert isinstance(rec.get("reason"), str) and rec["reason"] and not path.exists()
    r = ArtifactRecord.from_producer(rec, weights=job.weights)
    assert r.status == "skipped" and r.why_not_ok == rec["reason"] and not r.has_file


@pytest.mark.parametrize("rt", _params(extra_slow=catalog.BUILTIN_ARTIFACT_RUNTIMES))
def test_int8_records_carry_their_census(job, rt):
    b = _builder(rt)
    if b.int8 is None:
        pytest.skip(f"{rt} offers no int8")
    _present(job, rt)
    if catalog.info(rt).requires and "openvino.fp32_model" not in job.memo:
        b.fp32(job)                       # a derived format: its float phase hands the int8 its input
    recs = b.int8(job)
    assert recs, f"{rt} offers int8 but built none for {job.modes}"
    for r in recs:
        rec = ArtifactRecord.from_producer(r, weights=job.weights)
        assert rec.runtime == rt and rec.is_int8
        if rec.status == "skipped":
            assert rec.reason
            continue
        assert rec.has_file, rec.error
        assert rec.int8_mac_share is not None and 0.0 < rec.int8_mac_share <= 1.0, (rt, rec.int8_mac_share)
        assert rec.retention.accuracy is None      # random-init weights: redacted once, in the record
