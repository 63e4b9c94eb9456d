"""Issue #36: a ``.pte`` bounded as a ``.pt2`` is, and round 3's low findings.

- a ``.pte`` with data appended after what its header declares (1 GiB, as a sparse file), or larger
  than ``MAX_PTE_BYTES``, is refused before a byte more than its head is read (it used to load as
  ``verified``);
- a ``.pt2``'s library is loaded once: torch's ``aoti_load_package`` loaded it a second time when
  the first load raised, so its constructors ran twice;
- an OpenVINO error gives its reason line, not the heading above it ("Converting input model");
- a load failure names the path the user gave, never the private copy a ``.pt2`` is extracted
  from, nor ``<bytes>``.

No test needs ExecuTorch or a C++ compiler: the programs and packages are made by hand."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from drift_edge import runtime
from drift_edge.artifacts import Artifact
from drift_edge.backends.executorch import session as pte
from drift_edge.errors import BadInput

SHAPE = ["N", 6, 32, 32]
GIB = 1 << 30


def _manifest(folder: Path, name: str, runtime_: str, *, sha256: str | None = None) -> Path:
    """An export folder whose manifest lists ``folder/name`` (its sha256 computed unless given)."""
    f = folder / name
    digest = sha256 or hashlib.sha256(f.read_bytes()).hexdigest()
    m = {"arch": "drift", "preset": "tiny", "weights": "random-init", "input": {"name": "bands", "shape": SHAPE},
         "class_names": ["clean", "oil"],
         "artifacts": [{"path": name, "runtime": runtime_, "precision": "fp32", "sha256": digest,
                        "bytes": f.stat().st_size, "status": "ok"}]}
    (folder / "manifest.json").write_text(json.dumps(m))
    return folder


def _pte_head(extent: int) -> bytes:
    """The head of a .pte whose extended header (ExecuTorch >= 1.0, 32 bytes) declares ``extent``
    bytes: a 4 KiB program and its segments up to ``extent``."""
    program = 4096
    head = bytearray(64)
    head[0:4] = (16).to_bytes(4, "little")
    head[4:8] = b"ET12"
    head[8:12] = b"eh00"
    head[12:16] = (32).to_bytes(4, "little")
    head[16:24] = program.to_bytes(8, "little")
    head[24:32] = (program if extent > program else 0).to_bytes(8, "little")
    head[32:40] = max(extent - program, 0).to_bytes(8, "little")
    return bytes(head)


def _pte(path: Path, extent: int, size: int | None = None) -> Path:
    """A hand-made .pte: the head, zeros up to ``extent``, then ``size - extent`` appended bytes
    (a sparse file: nothing is written for them)."""
    with open(path, "wb") as f:
        f.write(_pte_head(extent))
        f.truncate(extent)
        if size is not None:
            f.truncate(size)
    return path


@pytest.fixture
def never_read(monkeypatch):
    """Reading an artifact's bytes fails the test: a bound must refuse the file before that."""
    def read(self):
        raise AssertionError(f"{self.path} was read before its size was checked")
    monkeypatch.setattr(Artifact, "read_verified", read)


# ---------------------------------------------------------------- the .pte size bound
def test_a_pte_with_a_gib_appended_is_refused_before_it_is_read(tmp_path, never_read):
    d = tmp_path / "tiny" / "drift"
    d.mkdir(parents=True)
    _pte(d / "model.pte", 16384, 16384 + GIB)
    _manifest(d, "model.pte", "executorch", sha256="0" * 64)   # never hashed: refused on its size first
    with pytest.raises(BadInput) as e:
        runtime.load(d, runtime="executorch")
    assert str(e.value) == (f"{d / 'model.pte'}: {16384 + GIB:,} bytes, but its header declares 16,384 (program and "
                            f"segments): {GIB:,} bytes appended after them; refusing it, re-export the .pte")


def test_a_pte_above_the_bound_is_refused_whatever_its_header(tmp_path, monkeypatch, never_read):
    d = tmp_path / "tiny" / "drift"
    d.mkdir(parents=True)
    (d / "model.pte").write_bytes(b"\0" * 5000)                # no extended header: only the bound applies
    _manifest(d, "model.pte", "executorch")
    monkeypatch.setattr(pte, "MAX_PTE_BYTES", 4096)
    with pytest.raises(BadInput, match=r"model\.pte: 5,000 bytes, more than the 4,096 a \.pte may hold"):
        runtime.load(d, runtime="executorch")


@pytest.mark.parametrize("size, ok", [(8192, True), (8192 + pte.PTE_SLACK, True), (8192 + pte.PTE_SLACK + 1, False),
                                      (8191, False)])
def test_the_bound_is_the_length_the_header_declares(size, ok):
    head = _pte_head(8192)
    assert pte.pte_extent(head) == 8192 and pte.pte_extent(_pte_head(4096)) == 4096
    if ok:
        pte.check_pte_size(size, head, "m.pte")
    else:
        with pytest.raises(BadInput, match="appended" if size > 8192 else "truncated"):
            pte.check_pte_size(size, head, "m.pte")
    assert pte.pte_extent(head[:16]) is None and pte.pte_extent(b"\0" * 64) is None


def test_bytes_and_paths_are_bounded_too(tmp_path):
    p = _pte(tmp_path / "m.pte", 4096, 4096 + (1 << 20))
    for load in (lambda: pte.load_pte(p), lambda: pte.read_metadata(p),
                 lambda: pte.load_pte(p.read_bytes(), label="exports/tiny/drift/model.pte")):
        with pytest.raises(BadInput, match="1,048,576 bytes appended"):
            load()


def test_a_pte_within_its_bound_reaches_executorch_named_as_given(tmp_path):
    """Past the bound, a message still names the path the user gave, not ``<bytes>``."""
    d = tmp_path / "tiny" / "drift"
    d.mkdir(parents=True)
    _pte(d / "model.pte", 8192)
    _manifest(d, "model.pte", "executorch")
    with pytest.raises(BadInput) as e:
        runtime.load(d, runtime="executorch")
    assert str(e.value).startswith(f"{d / 'model.pte'}: ExecuTorch "), str(e.value)


# ---------------------------------------------------------------- .pt2: one load, the user's path
@pytest.fixture
def broken_pt2(tmp_path):
    """A package torch's reader accepts whose library cannot be loaded (dlopen: not an ELF of this
    machine), in an export folder."""
    from torch.export.pt2_archive._package import PT2ArchiveWriter
    from torch.export.pt2_archive.constants import AOTINDUCTOR_DIR
    d = tmp_path / "tiny" / "drift"
    d.mkdir(parents=True)
    with PT2ArchiveWriter(str(d / "model.pt2")) as w:
        w.write_string(f"{AOTINDUCTOR_DIR}model/abc.wrapper_metadata.json", json.dumps({"AOTI_DEVICE_KEY": "cpu"}))
        w.write_bytes(f"{AOTINDUCTOR_DIR}model/abc.wrapper.so", b"\x7fELF" + b"\0" * 60)
        w.write_string(f"{AOTINDUCTOR_DIR}model/abc.wrapper.cpp", "// nothing")
    _manifest(d, "model.pt2", "pt2")
    return d


@pytest.fixture
def loader_calls(monkeypatch):
    """Every construction of torch's AOTInductor package loader (each loads the package's library)."""
    import torch
    calls = []

    class Counted(torch._C._aoti.AOTIModelPackageLoader):
        def __init__(self, *a):
            calls.append(a)
            super().__init__(*a)
    monkeypatch.setattr(torch._C._aoti, "AOTIModelPackageLoader", Counted)
    return calls


def test_a_pt2_library_is_loaded_once_even_when_loading_fails(broken_pt2, loader_calls):
    from drift_edge.backends.pt2.runtime import load_pt2
    with pytest.raises(BadInput, match="AOTInductor cannot load it"):
        load_pt2((broken_pt2 / "model.pt2").read_bytes(), label="model.pt2")
    assert len(loader_calls) == 1


def test_a_pt2_that_fails_to_load_is_named_as_given_never_by_its_private_copy(broken_pt2, loader_calls):
    with pytest.raises(BadInput) as e:
        runtime.load(broken_pt2, runtime="pt2", allow_code=True)
    msg = str(e.value)
    assert msg.startswith(f"{broken_pt2 / 'model.pt2'}: AOTInductor cannot load it: "), msg
    assert "drift-edge-pt2-" not in msg and "aotinductor_" not in msg and "<bytes>" not in msg, msg
    assert "data/aotinductor/model/abc.wrapper.so" in msg and len(loader_calls) == 1


# ---------------------------------------------------------------- OpenVINO: the reason line
OV_READ = ("Exception from src/inference/src/cpp/core.cpp:105:\nCheck 'false' failed at "
           "src/frontends/common/src/frontend.cpp:53:\nConverting input model\n"
           "node <layer> is missing mandatory attribute: name at offset 59\n\n")
OV_CONVERT = ("Check 'false' failed at src/frontends/common_translators/src/unconverted_ops_report.cpp:150:\n"
              "FrontEnd API failed with OpConversionFailure:\nModel wasn't fully converted. Failed operations "
              "detailed log:\n-- Conv-20 with a message:\n[ONNX Frontend] Conversion failed for Conv-20\n\n"
              "Summary:\n-- No conversion rule found for operations: NoSuchOp-20\n"
              "-- Conversion is failed for: Conv-20\n")


def test_an_openvino_error_gives_its_reason_not_its_heading():
    from drift_edge.backends.openvino.availability import reason_of
    assert reason_of(RuntimeError(OV_READ)) == "node <layer> is missing mandatory attribute: name at offset 59"
    assert reason_of(RuntimeError(OV_CONVERT)) == ("No conversion rule found for operations: NoSuchOp-20; "
                                                   "Conversion is failed for: Conv-20")
    assert reason_of(RuntimeError("plain")) == "plain" and reason_of(RuntimeError("")) == ""


def test_an_ir_openvino_cannot_read_is_refused_with_the_reason(tmp_path):
    pytest.importorskip("openvino")
    from drift_edge.backends.openvino.compiled import compile_ir
    meta = json.dumps({"input": {"shape": SHAPE}, "class_names": ["clean", "oil"], "precision": "fp32"})
    xml = tmp_path / "model.xml"
    xml.write_text('<?xml version="1.0"?>\n<net name="x" version="11"><layers><layer id="0" type="Parameter" '
                   'version="opset1"><data shape="1,6,32,32" element_type="f32"/></layer></layers><edges/>'
                   f'<rt_info><drift_edge value="{meta.replace(chr(34), "&quot;")}"/></rt_info></net>\n')
    with pytest.raises(BadInput) as e:
        compile_ir(xml, threads=1, verify=False)
    want = f"{xml}: OpenVINO cannot read it: node <layer> is missing mandatory attribute"
    assert str(e.value).startswith(want), e.value


def test_a_failed_openvino_variant_records_the_reason_line():
    from drift_edge.backends.openvino.build import _failed
    rec = _failed({}, RuntimeError(OV_READ))
    assert rec["status"] == "failed"
    assert rec["error"] == "RuntimeError: node <layer> is missing mandatory attribute: name at offset 59"
