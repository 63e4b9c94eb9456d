"""Per-node time of an ONNX Runtime artifact, from ONNX Runtime's own profiler.

The session is the deploy session's (:func:`.session.session_options`: the same threads, spinning,
sequential execution and full graph optimisation) with ``enable_profiling`` on, opened on the
verified bytes of the artifact. ONNX Runtime writes a Chrome-trace JSON: one ``model_run`` event
per run and one ``<node>_kernel_time`` event per executed node of the *optimised* graph, with its
op type, provider and input element types. The optimised graph is saved beside it (a temporary
file), so that each executed node's domain and tensor names are known: the profile maps them back
to the model's layers (drift_edge.profile.layers). The first ``warmup`` runs are left out.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from ...artifacts import Artifact
from ...errors import BadInput, reason_line
from ...telemetry import disable_telemetry
from .session import session_options

TOOL = "onnxruntime profiler (SessionOptions.enable_profiling, Chrome trace)"
#: element types ONNX Runtime's trace names, shortened as the profile tables print them
_TYPES = {"float": "f32", "uint8": "u8", "int8": "i8", "int32": "i32", "int64": "i64", "float16": "f16",
          "bfloat16": "bf16", "bool": "bool"}


def _types(shapes) -> list[str]:
    out = []
    for entry in shapes or []:
        for name in entry:
            out.append(_TYPES.get(name, name))
    return out


def _graph_nodes(path: Path) -> dict[str, dict]:
    import onnx
    model = onnx.load(str(path), load_external_data=False)
    return {n.name: {"domain": n.domain or "ai.onnx", "inputs": [i for i in n.input if i],
                     "outputs": [o for o in n.output if o]} for n in model.graph.node}


def profile_artifact(art: Artifact, x: np.ndarray, *, threads: int | None, runs: int, warmup: int = 3,
                     spin: bool = True) -> dict:
    """Run ``x`` ``warmup + runs`` times through a profiled deploy session of ``art``; per node of
    the optimised graph: its median time per run (ms), calls per run, op type, domain, input and
    output element types and tensor names. ``run_ms``: each measured run's own time
    (``model_run``), ``node_sum_ms``: the node times of each run summed."""
    disable_telemetry()
    import onnxruntime as ort
    data = art.read_verified()
    with tempfile.TemporaryDirectory(prefix="drift-edge-ortprof-") as tmp:
        so = session_options(threads, spin)
        so.enable_profiling = True
        so.profile_file_prefix = str(Path(tmp) / "trace")
        so.optimized_model_filepath = str(Path(tmp) / "optimized.onnx")
        so.log_severity_level = 3   # the saved "all" graph is host-specific: that is the point here
        try:
            sess = ort.InferenceSession(data, sess_options=so, providers=["CPUExecutionProvider"])
        except Exception as e:  # noqa: BLE001 - ORT raises its own types
            raise BadInput(f"{art.path}: ONNX Runtime cannot load it: {reason_line(e)}") from None
        name = sess.get_inputs()[0].name
        x = np.ascontiguousarray(x, dtype=np.float32)
        for _ in range(warmup + runs):
            sess.run(None, {name: x})
        trace = Path(sess.end_profiling())
        events = json.loads(trace.read_text(encoding="utf-8"))
        graph = _graph_nodes(Path(tmp) / "optimized.onnx")
    return _summarise(events, graph, warmup, runs, threads)


def _summarise(events: list, graph: dict, warmup: int, runs: int, threads) -> dict:
    model_runs = sorted((e for e in events if e.get("cat") == "Session" and e.get("name") == "model_run"),
                        key=lambda e: e["ts"])[warmup:]
    windows = [(e["ts"], e["ts"] + e["dur"]) for e in model_runs]
    per_node: dict[str, list[float]] = {}
    calls: dict[str, int] = {}
    meta: dict[str, dict] = {}
    sums = [0.0] * len(windows)
    for e in events:
        if e.get("cat") != "Node" or not str(e.get("name", "")).endswith("_kernel_time"):
            continue
        run = next((i for i, (a, b) in enumerate(windows) if a <= e["ts"] <= b), None)
        if run is None:
            continue
        node = e["name"][: -len("_kernel_time")]
        ms = e["dur"] / 1e3
        per_node.setdefault(node, [0.0] * len(windows))[run] += ms
        calls[node] = calls.get(node, 0) + 1
        sums[run] += ms
        if node not in meta:
            args = e.get("args") or {}
            g = graph.get(node, {})
            meta[node] = {"op_type": args.get("op_name"), "domain": g.get("domain"),
                          "provider": args.get("provider"), "in_types": _types(args.get("input_type_shape")),
                          "out_types": _types(args.get("output_type_shape")),
                          "inputs": g.get("inputs", []), "outputs": g.get("outputs", [])}
    nodes = [{"name": n, **meta[n], "ms": float(np.median(t)), "calls": calls[n] / max(1, len(windows))}
             for n, t in per_node.items()]
    nodes.sort(key=lambda r: -r["ms"])
    return {"tool": TOOL, "runs": len(windows), "warmup": warmup, "threads": threads,
            "run_ms": [(b - a) / 1e3 for a, b in windows], "node_sum_ms": sums, "nodes": nodes}


_SAVED = "_ReshapedSavedOutput"


def activations(model_bytes: bytes, x: np.ndarray) -> dict[str, list[np.ndarray]]:
    """Every float activation of an ONNX graph (made graph outputs by ONNX Runtime's
    ``qdq_loss_debug``), by tensor name, one array per sample of ``x``, through a file session
    with the options that deploy."""
    from onnxruntime.quantization.qdq_loss_debug import modify_model_output_intermediate_tensors

    from .session import file_session
    with tempfile.TemporaryDirectory(prefix="drift-edge-acts-") as tmp:
        src, aug = Path(tmp) / "model.onnx", Path(tmp) / "model.aug.onnx"
        src.write_bytes(model_bytes)
        modify_model_output_intermediate_tensors(src, aug)
        sess = file_session(aug, quiet=True)
    inp = sess.get_inputs()[0].name
    outs = [o.name for o in sess.get_outputs() if o.name.endswith(_SAVED)]   # the saved copies only
    acts: dict[str, list[np.ndarray]] = {}
    for i in range(len(x)):
        for o, v in zip(outs, sess.run(outs, {inp: np.ascontiguousarray(x[i:i + 1], dtype=np.float32)})):
            acts.setdefault(o[: -len(_SAVED)], []).append(np.asarray(v))
    return acts
