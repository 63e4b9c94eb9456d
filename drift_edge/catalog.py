"""Which runtimes this drift-edge knows: one :class:`BackendInfo` per runtime, the data every layer
asks instead of a list of its own (manifest schema, file suffixes, ``--formats``, ``--runtime``,
profiles, code trust, report labels). Standard library only: the manifest reader and the deploy
path consult it without importing any runtime.

The six built-in backends are registered here. A runtime from outside (ExecuTorch, a vendor
runtime) is one module that defines ``BACKEND = BackendInfo(...)`` and the functions of the
``Backend`` protocol (``drift_edge.backends.base``); it is found

- by the ``DRIFT_EDGE_BACKENDS`` environment variable (comma-separated module names), which every
  process drift-edge starts inherits (the bench's workers included), or
- by an installed package's entry point in the group ``drift_edge.backends``.

A plugin that cannot be imported, or whose ``BACKEND`` is not a BackendInfo, is a clear error
(exit 2) naming the module: a backend that silently disappears would make a budget vanish.
"""
from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field

from .errors import BadInput

PLUGINS_ENV = "DRIFT_EDGE_BACKENDS"
ENTRY_POINT_GROUP = "drift_edge.backends"


@dataclass(frozen=True)
class BackendInfo:
    """What the layers above need to know of one runtime without importing it.

    ``module``: the backend module (``open_artifact``; for a plugin also ``read_metadata(path)
    -> str`` and, where ``format`` is set, ``export_fp32(model, path, example, metadata) -> dict``
    and ``file_session(path, threads=None) -> Session``). ``format``: the ``export --formats``
    name that builds it, None where the export builds it from another format or not at all.
    ``artifacts``: precision -> file name in an export folder. ``runs_code``: loading a file runs
    code (TorchScript, ``.pt2``): only files signed by this installation load without
    ``--trust-code``. ``torch_threads``: the bench worker sets torch's thread count for it.
    ``target_machines``: where a runtime is built for a CPU family other than the one it may be
    measured on (ExecuTorch + XNNPACK: ``aarch64``), the ``platform.machine()`` names of that
    family; a latency measured elsewhere carries ``off_target`` as its label
    (:func:`latency_note`) and is never ranked as the target's.

    What every list of runtimes (report labels and order, robustness order, plot markers and
    colours, export formats, the profiler's runtimes) reads instead of a list of its own:
    ``order`` (where the runtime stands in a report, a plot or a robustness table: lower first,
    the name breaking ties), ``marker`` (matplotlib marker of its points), ``colors`` (precision
    -> plot colour), ``default_format`` (``export`` builds it without ``--formats``),
    ``profiled`` (``drift-edge profile`` has a per-layer profiler for it) and ``not_profiled``
    (why not, where it has none). How it is built: ``builder`` (the module of its Builder verbs,
    ``drift_edge.backends.base.Builder``; default ``module``), ``requires`` (the formats its fp32
    artifact is built from: OpenVINO converts the validated ONNX) and ``int8_requires`` (the
    formats its int8 variants are built from); ``int8_knobs``: what of its int8 build the fallback
    ladder (``drift_edge.quantize.fallback``) may turn besides the shared stages:
    ``calibration-levels`` (percentile levels and entropy ranges), ``activation`` (uint8 or int8
    activations), ``weight-type`` (uint8 weights, per-tensor weights)."""
    runtime: str
    module: str
    precisions: tuple[str, ...]
    label: str
    suffixes: tuple[str, ...] = ()
    format: str | None = None
    artifacts: dict = field(default_factory=dict)
    runs_code: bool = False
    torch_threads: bool = False
    builtin: bool = False
    target_machines: tuple[str, ...] = ()
    off_target: str | None = None
    order: int = 100
    marker: str = "o"
    colors: dict = field(default_factory=dict)
    default_format: bool = False
    profiled: bool = False
    not_profiled: str | None = None
    builder: str | None = None
    requires: tuple[str, ...] = ()
    int8_requires: tuple[str, ...] = ()
    int8_knobs: tuple[str, ...] = ()
    #: ``"module:function"`` of a probe ``() -> (ok, why)`` that says, without raising and before any
    #: worker starts, whether the runtime can run on this host (None: it comes with drift-edge's own
    #: dependencies)
    availability: str | None = None

    @property
    def build_module(self) -> str:
        """The module of its :class:`~drift_edge.backends.base.Builder` verbs (export, metadata,
        file session, int8): ``builder``, else the backend module itself (a plugin's one module)."""
        return self.builder or self.module

    @property
    def is_artifact(self) -> bool:
        """It runs a file of an export (eager ``torch`` runs the checkpoint)."""
        return bool(self.suffixes)


_B = "drift_edge.backends"
_BUILTIN = (
    BackendInfo("torch", f"{_B}.torch_eager.session", ("fp32",), "PyTorch eager", torch_threads=True, builtin=True,
                order=0, marker="o", colors={"fp32": "#555555"},
                not_profiled="eager PyTorch is the reference, not a deployed artifact"),
    BackendInfo("torchscript", f"{_B}.torchscript.session", ("fp32", "int8-dynamic", "int8-static"), "TorchScript",
                suffixes=(".ts", ".pt", ".torchscript"), format="torchscript", runs_code=True, torch_threads=True,
                artifacts={"fp32": "model.ts", "int8-dynamic": "model.int8-dynamic.ts",
                           "int8-static": "model.int8-static.ts"}, builtin=True,
                order=1, marker="s", colors={"fp32": "#1f77b4", "int8-dynamic": "#9ecae1", "int8-static": "#08519c"},
                default_format=True, profiled=True, builder=f"{_B}.torchscript.build", int8_requires=("onnx",)),
    BackendInfo("onnxruntime", f"{_B}.onnxruntime.session", ("fp32", "int8-dynamic", "int8-static"), "ONNX Runtime",
                suffixes=(".onnx",), format="onnx",
                artifacts={"fp32": "model.onnx", "int8-dynamic": "model.int8-dynamic.onnx",
                           "int8-static": "model.int8-static.onnx"}, builtin=True,
                order=3, marker="^", colors={"fp32": "#ff7f0e", "int8-dynamic": "#fdd0a2", "int8-static": "#a63603"},
                default_format=True, profiled=True, builder=f"{_B}.onnxruntime.build", int8_requires=("onnx",),
                int8_knobs=("calibration-levels", "activation", "weight-type")),
    BackendInfo("openvino", f"{_B}.openvino.session", ("fp32", "bf16", "int8-static"), "OpenVINO",
                suffixes=(".xml",), format="openvino",
                artifacts={"fp32": "model.xml", "bf16": "model.xml", "int8-static": "model.int8-static.xml"},
                builtin=True, order=4, marker="v",
                colors={"fp32": "#bcbddc", "bf16": "#807dba", "int8-static": "#3f007d"},
                default_format=True, profiled=True, builder=f"{_B}.openvino.build", requires=("onnx",),
                availability=f"{_B}.openvino.availability:openvino_available"),
    BackendInfo("pt2", f"{_B}.pt2.session", ("fp32", "int8-static"), "PyTorch AOTInductor (.pt2)",
                suffixes=(".pt2",), format="pt2", runs_code=True, torch_threads=True,
                artifacts={"fp32": "model.pt2", "int8-static": "model.int8-static.pt2"}, builtin=True,
                order=2, marker="D", colors={"fp32": "#74c476", "int8-static": "#006d2c"}, builder=f"{_B}.pt2.build",
                not_profiled="AOTInductor compiles the graph into generated C++ kernels that fuse the work of "
                             "several layers and carry no layer names: per-kernel times could not be mapped to "
                             "the model's layers"),
    # a .pte is a flatbuffer (no code runs on load); XNNPACK runs on its own threadpool, not torch's
    BackendInfo("executorch", f"{_B}.executorch.session", ("fp32", "int8-static"), "ExecuTorch + XNNPACK (.pte)",
                suffixes=(".pte",), format="executorch",
                artifacts={"fp32": "model.pte", "int8-static": "model.int8-static.pte"}, builtin=True,
                target_machines=("aarch64", "arm64"), off_target="x86 XNNPACK, not the Arm target",
                order=5, marker="P", colors={"fp32": "#fdae6b", "int8-static": "#e6550d"}, profiled=True,
                builder=f"{_B}.executorch.build", availability=f"{_B}.executorch.availability:runtime_available"),
)

#: the built-in runtime names: every runtime, and those of artifact files (eager ``torch`` runs the checkpoint)
BUILTIN_RUNTIMES = tuple(i.runtime for i in _BUILTIN)
BUILTIN_ARTIFACT_RUNTIMES = tuple(i.runtime for i in _BUILTIN if i.is_artifact)

_INFOS: dict[str, BackendInfo] = {}
_LOADED: set[str] = set()       # plugin modules registered (each once)
_LOADING: set[str] = set()      # being imported now (a plugin that imports drift-edge asks again)
_FAILED: dict[str, str] = {}    # plugin module -> why it cannot be used (raised on every ask)
_ENTRY_POINTS: list[str] = []   # the installed entry points, scanned once per process
_SCANNED: list[bool] = []


def register(info: BackendInfo) -> BackendInfo:
    """Add a runtime; a name, a suffix or a format taken twice raises ValueError."""
    if not isinstance(info, BackendInfo):
        raise ValueError(f"a backend is registered with a BackendInfo, got {type(info).__name__}")
    if info.runtime in _INFOS:
        raise ValueError(f"backend {info.runtime!r} is already registered ({_INFOS[info.runtime].module})")
    for other in _INFOS.values():
        clash = set(info.suffixes) & set(other.suffixes)
        if clash:
            raise ValueError(f"backend {info.runtime!r}: suffix {sorted(clash)[0]} is {other.runtime!r}'s")
        if info.format is not None and info.format == other.format:
            raise ValueError(f"backend {info.runtime!r}: format {info.format!r} is {other.runtime!r}'s")
    _INFOS[info.runtime] = info
    return info


def _plugin_modules() -> list[str]:
    names = [m.strip() for m in os.environ.get(PLUGINS_ENV, "").split(",") if m.strip()]
    if not _SCANNED:              # entry points cost milliseconds a scan: once per process
        _SCANNED.append(True)
        try:
            from importlib.metadata import entry_points
            _ENTRY_POINTS.extend(ep.module for ep in entry_points(group=ENTRY_POINT_GROUP))   # "pkg.mod[:attr]"
        except Exception:  # noqa: BLE001 - a broken distribution's metadata must not stop drift-edge
            pass
    return list(dict.fromkeys(names + _ENTRY_POINTS))


def load_plugins() -> None:
    """Register the backends named by ``DRIFT_EDGE_BACKENDS`` and the entry points (each once);
    a plugin that cannot be used is BadInput every time it is asked for, never silently dropped."""
    for name in _plugin_modules():
        if name in _FAILED:
            raise BadInput(_FAILED[name])
        if name in _LOADED or name in _LOADING:
            continue
        _LOADING.add(name)
        try:
            _register_plugin(name)
        except BadInput as e:
            _FAILED[name] = str(e)
            raise
        finally:
            _LOADING.discard(name)
        _LOADED.add(name)


def _register_plugin(name: str) -> None:
    try:
        mod = importlib.import_module(name)
    except Exception as e:  # noqa: BLE001 - any failure of a plugin's import is the plugin's
        raise BadInput(f"backend plugin {name!r} ({PLUGINS_ENV} or entry point {ENTRY_POINT_GROUP}) cannot be "
                       f"imported: {type(e).__name__}: {e}; fix or unset it") from None
    info = getattr(mod, "BACKEND", None)
    if not isinstance(info, BackendInfo):
        raise BadInput(f"backend plugin {name!r} defines no BACKEND = drift_edge.catalog.BackendInfo(...)")
    if info.runtime not in _INFOS or _INFOS[info.runtime] != info:
        try:
            register(info)
        except ValueError as e:
            raise BadInput(f"backend plugin {name!r}: {e}") from None


def infos() -> tuple[BackendInfo, ...]:
    load_plugins()
    return tuple(_INFOS.values())


def info(runtime: str) -> BackendInfo | None:
    """The backend of ``runtime``; plugins are only looked for when the name is not a built-in
    (the deploy path of a built-in runtime imports no plugin)."""
    found = _INFOS.get(runtime)
    if found is not None and found.builtin:
        return found
    load_plugins()
    return _INFOS.get(runtime)


def is_artifact_runtime(runtime) -> bool:
    """Whether a manifest record may name ``runtime`` (built-ins answered without any plugin)."""
    found = info(runtime) if isinstance(runtime, str) else None
    return found is not None and found.is_artifact


def runs_code(runtime: str) -> bool:
    """Whether loading a file of ``runtime`` runs code (built-ins answered without any plugin)."""
    found = info(runtime)
    return found is not None and found.runs_code


def runtimes() -> tuple[str, ...]:
    """Every runtime, eager ``torch`` first."""
    return tuple(i.runtime for i in infos())


def artifact_runtimes() -> tuple[str, ...]:
    """The runtimes of artifact files (what a manifest's record may name)."""
    return tuple(i.runtime for i in infos() if i.is_artifact)


def formats() -> tuple[str, ...]:
    return tuple(i.format for i in infos() if i.format)


def runtime_of_format(fmt: str) -> str:
    return next(i.runtime for i in infos() if i.format == fmt)


def built_for(formats) -> tuple[BackendInfo, ...]:
    """The backends that build ``formats``, in the catalog's order (what ``export_arch`` loops over)."""
    wanted = set(formats)
    return tuple(i for i in infos() if i.format in wanted)


def suffix_runtime(suffix: str | None = None) -> dict[str, str]:
    """``{suffix: runtime}``; given a built-in ``suffix``, without loading any plugin."""
    if suffix is not None:
        hit = {s: i.runtime for i in _INFOS.values() if i.builtin for s in i.suffixes}
        if suffix in hit:
            return hit
    return {s: i.runtime for i in infos() for s in i.suffixes}


def order_key(runtime: str) -> tuple:
    """Where ``runtime`` stands in every list of runtimes shown (reports, plots, robustness):
    the backend's ``order``, then the name; a runtime no backend has comes last."""
    i = info(runtime)
    return (1000 if i is None else i.order, runtime)


def ordered(runtimes) -> list[str]:
    """``runtimes`` in :func:`order_key` order."""
    return sorted(runtimes, key=order_key)


def marker(runtime: str) -> str:
    i = info(runtime)
    return "o" if i is None else i.marker


def color(runtime: str, precision: str, default: str = "#2ca02c") -> str:
    i = info(runtime)
    return default if i is None else i.colors.get(precision, default)


def builtin_infos() -> tuple[BackendInfo, ...]:
    """The built-in backends (no plugin is looked for)."""
    return _BUILTIN


def default_formats() -> tuple[str, ...]:
    """What ``drift-edge export`` builds without ``--formats``."""
    return tuple(i.format for i in _BUILTIN if i.format and i.default_format)


def builtin_formats() -> tuple[str, ...]:
    return tuple(i.format for i in _BUILTIN if i.format)


def profiled_runtimes() -> tuple[str, ...]:
    """The built-in runtimes ``drift-edge profile`` has a per-layer profiler for."""
    return tuple(i.runtime for i in _BUILTIN if i.profiled)


def not_profiled_reason(runtime: str) -> str | None:
    i = info(runtime)
    return None if i is None else i.not_profiled


def label(runtime: str) -> str:
    i = info(runtime)
    return runtime if i is None else i.label


def latency_note(runtime: str, machine: str | None) -> str | None:
    """What a latency of ``runtime`` measured on ``machine`` (``platform.machine()``, a results
    file's ``host.machine``) must say of itself: None where it is the target's (or the runtime
    has no target family), else the backend's ``off_target`` label. An unknown machine is not
    the target."""
    i = info(runtime)
    if i is None or not i.target_machines:
        return None
    return None if str(machine or "").lower() in i.target_machines else (i.off_target or "not the target CPU")


#: the label of every latency measured on an emulated host (drift_edge.hostinfo.emulation)
EMULATED_NOTE = "emulated ({emulator}): not a latency"


def emulation_note(host: dict | None) -> str | None:
    """What every latency measured on ``host`` (a results file's ``host`` block) must say of itself
    where that host was emulated (``host.emulated``, drift_edge.hostinfo.emulation): the time is the
    emulator's, for any runtime; None for a real CPU."""
    host = host if isinstance(host, dict) else {}
    if host.get("emulated") is not True:
        return None
    emulator = host.get("emulator") if isinstance(host.get("emulator"), str) and host.get("emulator") else "emulator"
    return EMULATED_NOTE.format(emulator=emulator)


def is_emulated_note(note: str | None) -> bool:
    """Whether a record's ``latency_note`` is :func:`emulation_note`'s (not a backend's off-target label)."""
    return isinstance(note, str) and note.startswith("emulated (") and note.endswith("not a latency")


def host_latency_note(runtime: str, host: dict | None) -> str | None:
    """The label of a latency of ``runtime`` measured on ``host``: the emulation note where the
    host was emulated (before any other: no latency of it is one), else :func:`latency_note` of its
    machine. A labelled latency is shown, never ranked nor judged."""
    return emulation_note(host) or latency_note(runtime, (host if isinstance(host, dict) else {}).get("machine"))


def label_emulated(doc: dict) -> int:
    """Give every result of a results document measured on an emulated host (``host.emulated``)
    the emulation note where it carries none (results written by hand, or by a version that did not
    label them), so ``check`` judges none of them; how many were labelled."""
    note = emulation_note(doc.get("host") if isinstance(doc, dict) else None)
    n = 0
    for r in (doc.get("results") or []) if note else []:
        if isinstance(r, dict) and r.get("latency_note") != note:
            r["latency_note"], n = note, n + 1
    return n


def plugins() -> tuple[BackendInfo, ...]:
    """The backends registered from outside drift-edge."""
    return tuple(i for i in infos() if not i.builtin)


for _info in _BUILTIN:
    register(_info)
