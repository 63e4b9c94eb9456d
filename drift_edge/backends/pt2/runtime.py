"""Deploy side of AOTInductor packages (``.pt2``): load one and run it, with torch only (no
compiler, no drift-edge model or export code). Written by :mod:`drift_edge.backends.pt2.export`.

A ``.pt2`` is compiled for one CPU vector ISA and one batch range; a package compiled for an ISA
this CPU lacks is refused instead of crashing on an illegal instruction.

A ``.pt2`` is a zip that torch's loader extracts (miniz, in C++) before it ``dlopen``s the shared
library inside. Before torch sees the file, :func:`check_pt2_zip` checks every member: a plain
relative name (no ``..``, no absolute path, no backslash or NUL), a regular file or folder (no
symlink, device or FIFO), no duplicate, no encryption, and sizes that cannot fill the disk
(``MAX_MEMBER_BYTES`` each, in all at most ``MAX_INFLATION`` x the archive or ``MAX_TOTAL_BYTES``).
The package is then copied into a private folder (mode 0700) that the loader owns, torch's
extraction is pointed there (``TMPDIR``), and the folder is removed once the model is loaded. Its
shared library is loaded once (:func:`_load_privately`: one ``AOTIModelPackageLoader``, not
``aoti_load_package``, which loads it a second time when the first load raises), and a failure
names the package as the user gave it and the member inside, never the private copy. The
compiled code runs in the calling thread and follows ``torch.set_num_threads`` (``OMP_NUM_THREADS``
is read once, at ``import torch``), so :class:`Pt2Model` sets the count for each call and restores
the caller's.
"""
from __future__ import annotations

import io
import warnings
import zipfile
from pathlib import Path

import numpy as np
import torch

from ...errors import BadInput

__all__ = ["AOTI_METADATA_KEY", "MAX_BATCH", "PT2_METADATA_FILE", "Pt2Model", "load_pt2", "read_pt2_metadata"]

PT2_METADATA_FILE = "drift_edge.json"     # zip member <root>/extra/drift_edge.json
AOTI_METADATA_KEY = "drift_edge"          # key in aot_inductor.metadata (compiled into the .so)
AOTI_BATCH_KEY = "drift_edge.batch_range"  # "lo,hi": the batch sizes the package was compiled for
AOTI_THREADS_KEY = "drift_edge.compiled_for_threads"  # torch thread count while compiling
EXTRA_DIR = "extra/"
MAX_BATCH = 1024
#: zip limits of a package (the largest one this toolkit writes, paper DRIFT fp32, is ~0.2 GB, stored)
MAX_MEMBERS = 10_000
MAX_MEMBER_BYTES = 4 << 30
MAX_TOTAL_BYTES = 8 << 30
MAX_INFLATION = 20          # uncompressed / archive bytes (the toolkit's packages are stored: ~1)
MIN_TOTAL_CAP = 64 << 20    # any package may inflate to this much
_LOAD_LOCK = __import__("threading").Lock()    # TMPDIR is process-wide: one package load at a time


def check_pt2_zip(z: zipfile.ZipFile, archive_bytes: int, label: str) -> None:
    """Refuse (BadInput) a package whose members could write outside the extraction folder, are
    not plain files, repeat, are encrypted, or would inflate beyond the limits (module docstring)."""
    import stat
    infos = z.infolist()
    if len(infos) > MAX_MEMBERS:
        raise BadInput(f"{label}: {len(infos)} zip members (more than {MAX_MEMBERS}); not a drift-edge package")
    seen: set[str] = set()
    total = 0
    cap = min(MAX_TOTAL_BYTES, max(MIN_TOTAL_CAP, MAX_INFLATION * int(archive_bytes)))
    for i in infos:
        name = i.orig_filename          # as stored: zipfile's filename stops at a NUL, miniz's may not
        parts = name.split("/")
        if (not name or "\\" in name or "\x00" in name or name.startswith("/") or ":" in parts[0]
                or any(p in ("..", ".") for p in parts)):
            raise BadInput(f"{label}: zip member {name!r} is not a plain relative path (it could be written "
                           "outside the extraction folder); refusing the package")
        if name in seen:
            raise BadInput(f"{label}: zip member {name!r} appears twice; refusing the package")
        seen.add(name)
        kind = stat.S_IFMT(i.external_attr >> 16)     # 0: no type recorded (a plain file)
        if kind and kind not in (stat.S_IFREG, stat.S_IFDIR):
            raise BadInput(f"{label}: zip member {name!r} is not a regular file or folder (a symlink or "
                           "special file); refusing the package")
        if i.flag_bits & 0x1:
            raise BadInput(f"{label}: zip member {name!r} is encrypted; refusing the package")
        if i.file_size > MAX_MEMBER_BYTES:
            raise BadInput(f"{label}: zip member {name!r} inflates to {i.file_size:,} bytes (more than "
                           f"{MAX_MEMBER_BYTES:,}); refusing the package")
        total += i.file_size
        if total > cap:
            raise BadInput(f"{label}: the package inflates to more than {cap:,} bytes from {archive_bytes:,} "
                           "(a zip bomb?); refusing it")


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


#: the AOTI model of a package (``<root>/data/aotinductor/model/``), the one torch's default loads
AOTI_MODEL = "model"


def _aoti_loader(pkg: str):
    """The package's library loaded once: one ``AOTIModelPackageLoader`` (what torch's
    ``load_package`` builds), with no retry. ``aoti_load_package`` first tries the archive reader
    and, when that raises a RuntimeError (a library whose initialisation fails after its
    constructors ran, a model of another name), loads the package again as an "outdated" one, so
    the library's constructors would run twice."""
    from torch._inductor.package.package import AOTICompiledModel
    return AOTICompiledModel(torch._C._aoti.AOTIModelPackageLoader(pkg, AOTI_MODEL, False, 1, -1))


def _named_for_user(text: str, private: Path) -> str:
    """``text`` with the private copy named as what it is: ``<private>/<extraction folder>/`` is
    dropped (a member's path inside the package remains), the copy itself is "the package"."""
    import re
    root = re.escape(str(private))
    text = re.sub(root + r"/[^/\s]+/", "", text)
    return re.sub(root + r"(/model\.pt2)?", "the package", text)


def _load_privately(data: bytes, label: str = "<bytes>"):
    """The package in ``data`` loaded (:func:`_aoti_loader`) from a copy in a private folder, with
    torch's extraction pointed into it; the folder is removed once the model is loaded (the shared
    library stays mapped). Python's own temporary folder is used as the base (it skips a TMPDIR
    that does not exist), so a missing or unwritable TMPDIR does not break loading. A failure is
    BadInput naming ``label`` (the path the user gave) and the member, not the private copy."""
    import os
    import shutil
    import tempfile

    from ...errors import reason_line
    private = Path(tempfile.mkdtemp(prefix="drift-edge-pt2-"))      # mode 0700
    try:
        pkg = private / "model.pt2"
        pkg.write_bytes(data)
        with _LOAD_LOCK:
            before = os.environ.get("TMPDIR")
            os.environ["TMPDIR"] = str(private)
            try:
                with warnings.catch_warnings():
                    # torch's own pytree deprecation noise on every load; nothing of ours
                    warnings.filterwarnings("ignore", message=r".*LeafSpec.*", category=FutureWarning)
                    return _aoti_loader(str(pkg))
            except Exception as e:  # noqa: BLE001 - torch raises RuntimeError (dlopen, a corrupt member)
                raise BadInput(f"{label}: AOTInductor cannot load it: "
                               f"{_named_for_user(reason_line(e), private)}") from None
            finally:
                if before is None:
                    os.environ.pop("TMPDIR", None)
                else:
                    os.environ["TMPDIR"] = before
    finally:
        shutil.rmtree(private, ignore_errors=True)


def load_pt2(source, threads: int | None = None, label: str | None = None) -> Pt2Model:
    """Load a ``.pt2`` (a path, or its verified bytes) with torch's AOTInductor package loader
    only (no compiler, no drift-edge model code), its library once. Refuses a package compiled for
    a vector ISA this CPU lacks (BadInput). ``label``: the path messages name (the one the user
    gave, for bytes read from it)."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        data, label = bytes(source), label or "<bytes>"
    else:
        label = label or str(source)
        try:
            data = Path(source).read_bytes()
        except OSError as e:
            raise BadInput(f"{label}: cannot be read ({e.strerror or type(e).__name__})") from None
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            check_pt2_zip(z, len(data), label)
            names = z.namelist()
            meta_names = [n for n in names if n.endswith(f"/{EXTRA_DIR}{PT2_METADATA_FILE}")]
            wrap = [n for n in names if n.endswith("wrapper_metadata.json")]
            meta_json = z.read(meta_names[0]).decode("utf-8") if meta_names else None
            import json
            aoti_meta = json.loads(z.read(wrap[0])) if wrap else {}
    except (zipfile.BadZipFile, EOFError, UnicodeDecodeError, ValueError) as e:
        if isinstance(e, BadInput):
            raise
        raise BadInput(f"{label}: corrupt or not a .pt2 package ({type(e).__name__})") from None
    if meta_json is None and AOTI_METADATA_KEY in aoti_meta:
        meta_json = aoti_meta[AOTI_METADATA_KEY]
    isa = aoti_meta.get("AOTI_CPU_ISA")
    if isa:
        host = _host_isas()
        if isa.upper() not in host:
            raise BadInput(f"{label}: compiled for CPU ISA {isa!r}; this CPU supports "
                             f"{', '.join(host) or 'no vector ISA known to inductor'}; "
                             "re-export the .pt2 on the target")
    loaded = _load_privately(data, label)
    # what the compiled library itself carries (AOTI metadata is compiled into the .so): the zip's
    # copies are plain files anyone can edit, so they must agree with it, and the library's rule
    try:
        compiled = dict(loaded.get_metadata())
    except Exception:  # noqa: BLE001 - an older torch without get_metadata: the zip's copy stands
        compiled = {}
    for key in (AOTI_METADATA_KEY, AOTI_BATCH_KEY):
        if key in compiled and key in aoti_meta and compiled[key] != aoti_meta[key]:
            raise BadInput(f"{label}: its {key} metadata differs from the one compiled into its library; "
                           "the package was edited: refusing it")
    if compiled.get(AOTI_METADATA_KEY) is not None:
        if meta_json is not None and meta_json != compiled[AOTI_METADATA_KEY]:
            raise BadInput(f"{label}: its drift-edge metadata file differs from the one compiled into its library; "
                           "the package was edited: refusing it")
        meta_json = compiled[AOTI_METADATA_KEY]
    return Pt2Model(loaded, meta_json, {**aoti_meta, **compiled}, threads)
