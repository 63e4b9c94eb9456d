"""Deploy side of AOTInductor packages (``.pt2``): load one and run it, with torch only (no
compiler, no drift-edge model or export code). Written by :mod:`drift_edge.export.pt2`.

A ``.pt2`` is compiled for one CPU vector ISA and one batch range; a package compiled for an ISA
this CPU lacks is refused instead of crashing on an illegal instruction. The compiled code runs in
the calling thread and follows ``torch.set_num_threads`` (``OMP_NUM_THREADS`` is read once, at
``import torch``), so :class:`Pt2Model` sets the count for each call and restores the caller's.
"""
from __future__ import annotations

import io
import warnings
import zipfile
from pathlib import Path

import numpy as np
import torch

from .errors import BadInput

__all__ = ["AOTI_METADATA_KEY", "MAX_BATCH", "PT2_METADATA_FILE", "Pt2Model", "load_pt2", "read_pt2_metadata"]

PT2_METADATA_FILE = "drift_edge.json"     # zip member <root>/extra/drift_edge.json
AOTI_METADATA_KEY = "drift_edge"          # key in aot_inductor.metadata (compiled into the .so)
AOTI_BATCH_KEY = "drift_edge.batch_range"  # "lo,hi": the batch sizes the package was compiled for
AOTI_THREADS_KEY = "drift_edge.compiled_for_threads"  # torch thread count while compiling
EXTRA_DIR = "extra/"
MAX_BATCH = 1024


def _member(path: Path, suffix: str) -> bytes:
    with zipfile.ZipFile(path) as z:
        names = [n for n in z.namelist() if n.endswith(suffix)]
        if not names:
            raise KeyError(suffix)
        return z.read(names[0])


def read_pt2_metadata(path) -> str:
    """The embedded drift-edge JSON (text) of a ``.pt2``, read with ``zipfile`` only."""
    path = Path(path)
    try:
        return _member(path, f"/{EXTRA_DIR}{PT2_METADATA_FILE}").decode("utf-8")
    except KeyError:
        meta = _aoti_metadata(path)
        if AOTI_METADATA_KEY in meta:
            return meta[AOTI_METADATA_KEY]
        raise BadInput(f"{path}: no embedded drift-edge metadata") from None


def _aoti_metadata(path) -> dict:
    """AOTI's own metadata (``*.wrapper_metadata.json``: ``AOTI_CPU_ISA``, ``AOTI_DEVICE_KEY`` and
    the user dict), read from the zip."""
    import json
    try:
        return json.loads(_member(Path(path), "wrapper_metadata.json"))
    except (KeyError, ValueError):
        return {}


# ---------------------------------------------------------------- loading
def _host_isas() -> list[str]:
    from torch._inductor import cpu_vec_isa
    return [str(i).upper() for i in cpu_vec_isa.valid_vec_isa_list()]


class Pt2Model:
    """A loaded ``.pt2``: ``model(x)`` maps float32 numpy ``[N, B, H, W]`` to logits ``[N, C]``,
    any N: a batch larger than the compiled range runs in pieces (batch-1 calls for the default
    fixed-batch package).

    ``threads``: the OpenMP/intra-op thread count for each call, set before it and the caller's
    count restored after it (None: the caller's count). ``info`` records the count in force as
    read back inside the last call, the compiled ISA and the batch range."""

    def __init__(self, loaded, metadata_json: str | None, aoti_meta: dict, threads: int | None):
        import json
        self._model = loaded
        self.threads = int(threads) if threads else None
        self.metadata_json = metadata_json
        self.metadata = json.loads(metadata_json) if metadata_json else {}
        shape = (self.metadata.get("input") or {}).get("shape") or []
        self._chw = tuple(int(v) for v in shape[1:4]) if len(shape) == 4 else None
        lo, _, hi = str(aoti_meta.get(AOTI_BATCH_KEY, f"1,{MAX_BATCH}")).partition(",")
        self.batch_range = (int(lo), int(hi or lo))
        ct = aoti_meta.get(AOTI_THREADS_KEY)
        self.compiled_for_threads = int(ct) if ct and str(ct).isdigit() else None
        self.info = {"runtime": "pt2", "cpu_isa": aoti_meta.get("AOTI_CPU_ISA"),
                     "batch_range": list(self.batch_range), "compiled_for_threads": self.compiled_for_threads,
                     "threads_in_force": None,
                     "interop_threads": torch.get_num_interop_threads()}

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float32)
        if x.ndim != 4 or (self._chw is not None and tuple(x.shape[1:]) != self._chw):
            # the compiled code does not check shapes (AOTI_RUNTIME_CHECK_INPUTS is off): never
            # hand it an input it was not compiled for
            raise BadInput(f"pt2 model expects [N, {', '.join(map(str, self._chw or ('B', 'H', 'W')))}], "
                             f"got {list(x.shape)}")
        lo, hi = self.batch_range
        if len(x) < lo:
            raise BadInput(f"pt2 model was compiled for batches of {lo}..{hi}, got {len(x)}")
        prev = torch.get_num_threads()
        change = bool(self.threads) and prev != self.threads
        if change:
            torch.set_num_threads(self.threads)
        try:
            n = self.info["threads_in_force"] = torch.get_num_threads()
            self.info["threads_match_compiled"] = self.compiled_for_threads in (None, n)
            with torch.inference_mode():
                outs = [self._call(torch.from_numpy(x[i:i + hi])) for i in range(0, len(x), hi)]
            return outs[0] if len(outs) == 1 else np.concatenate(outs, 0)
        finally:
            if change:
                torch.set_num_threads(prev)

    def _call(self, t: torch.Tensor) -> np.ndarray:
        # the loader's typed ``run(list[Tensor]) -> list[Tensor]``: one tensor in, one out (our
        # models' call spec); AOTICompiledModel.__call__ would re-parse the pytree specs per call
        loader = getattr(self._model, "loader", None)
        if loader is not None and hasattr(loader, "run"):
            outs = loader.run([t])
            if len(outs) != 1:
                raise RuntimeError(f"pt2 model returned {len(outs)} outputs, expected the logits only")
            return outs[0].numpy()
        out = self._model(t)
        out = out[0] if isinstance(out, (list, tuple)) else out
        return out.numpy()


def load_pt2(source, threads: int | None = None) -> Pt2Model:
    """Load a ``.pt2`` (a path, or its verified bytes) with ``torch._inductor.aoti_load_package``
    only (no compiler, no drift-edge model code). Refuses a package compiled for a vector ISA
    this CPU lacks (``ValueError``)."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        buf = io.BytesIO(bytes(source))
        with zipfile.ZipFile(buf) as z:
            meta_names = [n for n in z.namelist() if n.endswith(f"/{EXTRA_DIR}{PT2_METADATA_FILE}")]
            wrap = [n for n in z.namelist() if n.endswith("wrapper_metadata.json")]
            meta_json = z.read(meta_names[0]).decode("utf-8") if meta_names else None
            import json
            aoti_meta = json.loads(z.read(wrap[0])) if wrap else {}
        buf.seek(0)
        target, label = buf, "<bytes>"
    else:
        p = Path(source)
        try:
            meta_json = read_pt2_metadata(p)
        except (ValueError, KeyError):
            meta_json = None
        aoti_meta, target, label = _aoti_metadata(p), str(p), str(p)
    isa = aoti_meta.get("AOTI_CPU_ISA")
    if isa:
        host = _host_isas()
        if isa.upper() not in host:
            raise BadInput(f"{label}: compiled for CPU ISA {isa!r}; this CPU supports "
                             f"{', '.join(host) or 'no vector ISA known to inductor'}; "
                             "re-export the .pt2 on the target")
    with warnings.catch_warnings():
        # torch's own pytree deprecation noise on every load; nothing of ours
        warnings.filterwarnings("ignore", message=r".*LeafSpec.*", category=FutureWarning)
        loaded = torch._inductor.aoti_load_package(target)
    return Pt2Model(loaded, meta_json, aoti_meta, threads)
