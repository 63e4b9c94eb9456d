"""``pt2``: ``torch.export`` + AOTInductor package (``.pt2``), PyTorch's supported deploy path.

- **Export**: ``torch.export.export(strict=False)`` of an eval copy. By default the package is
  compiled for a **fixed batch of 1** and :class:`Pt2Model` runs a batch of N as N batch-1 calls:
  measured on edge DRIFT (1 thread, interleaved rounds, one process), a dynamic-batch package
  (``Dim("batch", 1..MAX_BATCH)``, traced at batch 2 since a batch of 1 is specialised) is 1.4x
  slower at batch 1 for PT2E int8 (13.5 vs 9.5 ms; fp32 1.2x), presumably because inductor
  cannot specialise the oneDNN primitives to a symbolic batch. ``dynamic_batch=True`` builds the
  dynamic package (all four architectures export with it) for throughput work; if an
  architecture ever refused it, the export falls back to batch 1 and says so (``batch_note``). The batch range is in
  the record (``batch_range``) and in the package (AOTI metadata ``drift_edge.batch_range``).
- **Compile**: ``torch._inductor.aoti_compile_and_package`` with ``freezing`` on, *under
  ``torch.no_grad()``*: inductor applies freezing only when grad mode is off
  (``compile_fx``: ``config.freezing and not torch.is_grad_enabled()``), and without freezing the
  PT2E int8 patterns (``onednn`` qconv/qlinear) are not matched, so the int8 model silently runs
  float convolutions. ``cpp.dynamic_threads`` is on: otherwise inductor's C++ codegen bakes the
  compiling process's ``torch.get_num_threads()`` into the generated kernels (``num_threads(N)``
  clauses and reduction buffers sized for N; serial loops when N is 1), read from
  ``torch/_inductor/codegen/cpp.py``; with it the kernels ask ``omp_get_max_threads()`` at run time.
- **Metadata**: the drift-edge JSON is stored twice, both readable without compiling or loading:
  ``<root>/extra/drift_edge.json`` (a zip member, the PT2 archive's ``extra/`` folder, what
  :func:`read_pt2_metadata` and ``drift_edge.artifacts.read_metadata`` read) and the AOTI
  metadata dict (``aot_inductor.metadata["drift_edge"]``, compiled into the ``.so`` and returned
  by the loaded model's ``get_metadata()``, next to AOTI's own ``AOTI_CPU_ISA``).
- **Host specific**: the ``.so`` is compiled for the exporting host's vector ISA
  (``AOTI_CPU_ISA``, e.g. ``AVX512 AVX512_VNNI AMX_TILE``); :func:`load_pt2` refuses a package
  whose ISA this CPU lacks instead of dying on an illegal instruction. Export on (an ISA twin of)
  the target.
- **Threads**: the compiled model runs in the calling thread; its generated kernels
  (``#pragma omp parallel``) and its oneDNN calls use the calling thread's OpenMP thread count,
  which is what ``torch.set_num_threads`` sets (``omp_set_num_threads``). ``OMP_NUM_THREADS`` is
  read once, when the OpenMP runtime starts (at ``import torch``): setting it before
  ``aoti_load_package`` changes nothing. :func:`load_pt2` therefore sets the count for each call
  and restores the caller's afterwards (``info["threads_in_force"]`` is read back inside a call).
- **Compiled for a thread count**: with freezing, inductor prepacks the oneDNN weights in the
  layout oneDNN picks for the *compiling* process's thread count. Run at another count, oneDNN
  wants another blocking and reorders those weights on every call: paper DRIFT fp32 compiled at 2
  threads and run at 1 does 14 weight reorders per image (~350 ms under ONEDNN_VERBOSE), none
  when compiled at 1. So a ``.pt2`` is compiled for one deploy thread count (``threads=``, default
  the caller's ``torch.get_num_threads()``), recorded as ``compiled_for_threads`` (record and AOTI
  metadata ``drift_edge.compiled_for_threads``); :class:`Pt2Model` runs at any count but reports
  a mismatch in ``info``. (The edge int8 package does 6 small weight reorders per call at either
  count.)
- **Compiler**: AOTInductor needs a C++ compiler at export time (not at load time). Without one,
  :func:`export_pt2` returns a ``status: "skipped"`` record with the reason
  (:func:`pt2_available`).
"""
from __future__ import annotations

from ...errors import storage_error
from ...fileio import publish

import copy
import os
import shutil
import subprocess
import tempfile
import time
import traceback
import zipfile
from pathlib import Path

import torch

__all__ = [
    "AOTI_METADATA_KEY",
    "MAX_BATCH",
    "PT2_METADATA_FILE",
    "Pt2Model",
    "compile_package",
    "export_program",
    "export_pt2",
    "find_cxx",
    "load_pt2",
    "package_op_census",
    "pt2_available",
    "read_pt2_metadata",
    "skipped_record",
]

from ...warninglines import caught_warnings, warning_lines
from .runtime import (  # noqa: F401 - the deploy side reads what this side writes
    AOTI_BATCH_KEY,
    AOTI_METADATA_KEY,
    AOTI_THREADS_KEY,
    EXTRA_DIR,
    MAX_BATCH,
    PT2_METADATA_FILE,
    Pt2Model,
    _aoti_metadata,
    load_pt2,
    read_pt2_metadata,
)
COMPILER = "torch._inductor.aoti_compile_and_package (AOTInductor)"


# ---------------------------------------------------------------- compiler availability
def find_cxx() -> tuple[str | None, str]:
    """The C++ compiler inductor would use, found the way it searches for it
    (``torch._inductor.config.cpp.cxx``: ``$CXX`` or ``g++``; ``None`` entries mean "install g++
    via conda" and are skipped here), without installing anything. ``(path, version line)`` or
    ``(None, reason)``."""
    from torch._inductor import config
    cands = config.cpp.cxx if isinstance(config.cpp.cxx, (list, tuple)) else (config.cpp.cxx,)
    cands = [c for c in cands if c]
    if not cands:
        return None, "torch._inductor.config.cpp.cxx names no compiler"
    tried = []
    for c in cands:
        exe = shutil.which(c)
        if exe is None:
            tried.append(f"{c} (not on PATH)")
            continue
        try:
            out = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=30, check=True)
        except (OSError, subprocess.SubprocessError) as e:
            tried.append(f"{c} ({type(e).__name__})")
            continue
        first = (out.stdout or out.stderr).strip().splitlines()
        return exe, first[0] if first else c
    return None, "no working C++ compiler: tried " + ", ".join(tried)


def pt2_available() -> tuple[bool, str]:
    """Whether this host can *compile* a ``.pt2``: ``(True, "<cxx>: <version>")`` or
    ``(False, reason)``. Loading a ``.pt2`` needs no compiler."""
    if os.name == "nt":
        return False, "AOTInductor packaging is not supported on Windows by drift-edge"
    exe, info = find_cxx()
    if exe is None:
        return False, (f"{info}; AOTInductor needs a C++ compiler to build the .pt2 "
                       "(install g++ or set CXX); loading a .pt2 needs none")
    return True, f"{exe}: {info}"


def skipped_record(path, precision: str, reason: str) -> dict:
    from ...records import skipped_artifact
    return skipped_artifact(Path(path).name, "pt2", precision, reason)


# ---------------------------------------------------------------- export and compile
def export_program(model: torch.nn.Module, example: torch.Tensor, *, dynamic_batch: bool = False):
    """``(ExportedProgram, info)``: ``torch.export`` of an eval copy, batch dynamic when it works.
    A ``torch.fx.GraphModule`` (an exported/quantised graph, whose ``eval()`` raises) is exported
    as it is."""
    m = model if isinstance(model, torch.fx.GraphModule) else copy.deepcopy(model).eval()
    x = example.detach().to(torch.float32).contiguous()
    info: dict = {"exporter": f"torch.export.export (strict=False), torch {torch.__version__}"}
    t0 = time.perf_counter()
    if dynamic_batch:
        xb = x if x.shape[0] >= 2 else torch.cat([x[:1], x[:1]], 0)   # batch 1 would be specialised
        try:
            with torch.no_grad():
                batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
                ep = torch.export.export(m, (xb,), dynamic_shapes=({0: batch},), strict=False)
            info.update(dynamic_batch=True, batch_range=[1, MAX_BATCH], export_s=time.perf_counter() - t0)
            return ep, info
        except Exception as e:  # noqa: BLE001 - constraint violations come in many types
            first = str(e).strip().splitlines()[0][:200] if str(e).strip() else ""
            note = f"dynamic batch refused ({type(e).__name__}: {first}); fixed batch 1"
        t0 = time.perf_counter()
    else:
        note = "fixed batch 1 (the default: fastest at batch 1; larger batches run as batch-1 calls)"
    with torch.no_grad():
        ep = torch.export.export(m, (x[:1],), strict=False)
    info.update(dynamic_batch=False, batch_range=[1, 1], batch_note=note, export_s=time.perf_counter() - t0)
    return ep, info


def _batch_range(ep) -> list[int]:
    """``[lo, hi]`` of the exported program's batch dimension (``[1, 1]`` when fixed)."""
    spec = ep.graph_signature.user_inputs[0] if ep.graph_signature.user_inputs else None
    node = next((n for n in ep.graph.nodes if n.op == "placeholder" and n.name == spec), None)
    val = node.meta.get("val") if node is not None else None
    if val is None:
        return [1, 1]
    b = val.shape[0]
    if isinstance(b, int):
        return [b, b]
    vr = ep.range_constraints.get(b.node.expr)
    try:
        return [int(vr.lower), min(int(vr.upper), MAX_BATCH)]
    except (AttributeError, TypeError, ValueError, OverflowError):   # no range, or an unbounded one
        return [1, MAX_BATCH]


def _inductor_configs(metadata_json: str, freezing: bool, extra: dict | None, batch_range, threads: int) -> dict:
    cfg = {"freezing": bool(freezing), "cpp.dynamic_threads": True,
           # a fresh dict: inductor writes AOTI_* keys into the dict it is given
           "aot_inductor.metadata": {AOTI_METADATA_KEY: metadata_json,
                                     AOTI_BATCH_KEY: f"{batch_range[0]},{batch_range[1]}",
                                     AOTI_THREADS_KEY: str(int(threads))}}
    cfg.update(extra or {})
    return cfg


def compile_package(ep, path, metadata_json: str, *, freezing: bool = True, threads: int | None = None,
                    inductor_configs: dict | None = None) -> dict:
    """Compile ``ep`` into an AOTInductor package at ``path``, metadata embedded, written
    atomically (built in a temporary folder beside ``path``, renamed into place). Returns the
    compile info (seconds, compiler, CPU ISA compiled for)."""
    path = Path(path)
    if path.suffix != ".pt2":
        raise ValueError(f"{path}: an AOTInductor package must end in .pt2")
    path.parent.mkdir(parents=True, exist_ok=True)
    cxx, cxx_version = find_cxx()
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        tmp = tmpdir / path.name          # same file name: the archive's root folder is its stem
        batch_range = _batch_range(ep)
        prev = torch.get_num_threads()
        if threads:
            torch.set_num_threads(int(threads))
        cfg = _inductor_configs(metadata_json, freezing, inductor_configs, batch_range, torch.get_num_threads())
        t0 = time.perf_counter()
        try:
            with caught_warnings() as caught:
                with torch.no_grad():        # inductor freezes only with grad mode off
                    torch._inductor.aoti_compile_and_package(ep, package_path=str(tmp), inductor_configs=cfg)
        finally:
            compile_s = time.perf_counter() - t0
            compiled_threads = torch.get_num_threads()
            torch.set_num_threads(prev)
        _add_extra_file(tmp, PT2_METADATA_FILE, metadata_json)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        publish(tmp)
        os.replace(tmp, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    aoti_meta = _aoti_metadata(path)
    return {"compiler": COMPILER, "cxx": cxx, "cxx_version": cxx_version, "compile_s": round(compile_s, 3),
            "frozen": bool(freezing), "dynamic_threads": True, "cpu_isa": aoti_meta.get("AOTI_CPU_ISA"),
            "batch_range": batch_range, "compiled_for_threads": compiled_threads,
            "warnings": warning_lines(caught)}


def _add_extra_file(pt2: Path, name: str, text: str) -> None:
    """Append ``<root>/extra/<name>`` to the package (the PT2 archive's place for extra files)."""
    with zipfile.ZipFile(pt2, "a") as z:
        roots = {n.split("/", 1)[0] for n in z.namelist() if "/" in n}
        if len(roots) != 1:
            raise RuntimeError(f"{pt2.name}: expected one archive root folder, found {sorted(roots)}")
        z.writestr(f"{roots.pop()}/{EXTRA_DIR}{name}", text.encode("utf-8"), compress_type=zipfile.ZIP_STORED)


def export_pt2(model: torch.nn.Module, path, example: torch.Tensor, metadata_json: str, *,
               freezing: bool = True, dynamic_batch: bool = False, threads: int | None = None,
               precision: str = "fp32") -> dict:
    """Export ``model`` to an AOTInductor ``.pt2`` at ``path`` with ``metadata_json`` embedded.

    Returns the artifact record (``runtime: "pt2"``; no ``status``: the caller validates it, as for
    TorchScript). A host without a C++ compiler gets ``status: "skipped"`` and ``reason``; a
    failed export or compile gets ``status: "failed"`` with ``error`` and ``traceback``, and any
    previous file at ``path`` is left as it was. ``threads``: the thread count to compile for (the
    deploy count; default the caller's ``torch.get_num_threads()``), see the module docstring."""
    path = Path(path)
    ok, why = pt2_available()
    if not ok:
        return skipped_record(path, precision, why)
    try:
        ep, info = export_program(model, example, dynamic_batch=dynamic_batch)
        comp = compile_package(ep, path, metadata_json, freezing=freezing, threads=threads)
    except Exception as e:  # noqa: BLE001 - a compiler failure is a record, not a crash
        if storage_error(e) is not None:   # a full or failing disk stops the export
            raise
        msg = str(e).strip()
        rec = skipped_record(path, precision, "")
        rec.pop("reason")
        rec.update(status="failed", error=f"{type(e).__name__}: {msg.splitlines()[0][:300] if msg else ''}",
                   traceback=traceback.format_exc(limit=6))
        return rec
    return {"path": path.name, "runtime": "pt2", "precision": precision, **info, **comp,
            "versions": {"torch": torch.__version__}}


# ---------------------------------------------------------------- reading without loading
def package_op_census(path) -> dict[str, int]:
    """What the compiled model calls: ``aoti_torch_cpu_*`` shim calls in the package's generated
    wrapper (``_qconv_pointwise_tensor``, ``_qlinear_pointwise_tensor`` = oneDNN int8;
    ``mkldnn__convolution_pointwise`` / ``convolution`` = float), counted per name."""
    import re
    from collections import Counter
    with zipfile.ZipFile(path) as z:
        text = "".join(z.read(n).decode("utf-8", "replace") for n in z.namelist() if n.endswith(".wrapper.cpp"))
    calls = Counter(re.findall(r"\baoti_torch_cpu_([A-Za-z0-9_]+)\s*\(", text))
    return dict(sorted(calls.items()))
