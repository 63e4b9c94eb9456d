"""The ONNX Runtime backend's session: the session options every ONNX Runtime session of
drift-edge is opened with (:func:`session_options`), the deploy session of a verified artifact
(:func:`open_artifact`) and the file session (:func:`file_session`) that export validation, the int8
evaluation, the activation choice and the optimised-graph census open on a file not yet in a
manifest. Imports onnx/onnxruntime only when called: the deploy path never imports torch."""
from __future__ import annotations

from ...artifacts import ONNX_METADATA_KEY, Artifact, check_external_data, load_onnx_proto
from ...errors import BadInput, reason_line
from ...telemetry import disable_telemetry
from ..base import Session

RUNTIME = "onnxruntime"
PRECISIONS = ("fp32", "int8-dynamic", "int8-static")


def session_options(threads: int | None, spin: bool = True):
    """The session options of every ONNX Runtime session drift-edge opens: ``threads`` intra-op
    threads (ORT's default, all cores, when None), one inter-op thread, sequential execution, all
    graph optimisations, intra-op spinning on or off."""
    import onnxruntime as ort
    so = ort.SessionOptions()
    if threads:
        so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "1" if spin else "0")
    return so


#: graph optimisation levels a census may ask for (what deploys is "all")
ORT_LEVELS = ("all", "extended")


def file_session(model, threads: int | None = None, *, spin: bool = True, optimized_to=None,
                 level: str = "all", quiet: bool = False):
    """An ONNX Runtime CPU session on ``model`` (a path or the model's bytes) with the session
    options that deploy (:func:`session_options`): what export validation, the int8
    evaluation, the activation choice and the optimised-graph census open on a file that is not
    in a manifest yet, so that what they measure is what :func:`open_artifact` runs.
    ``optimized_to``: also save the optimised graph there; ``level``: ``"extended"`` for a census
    of what the layout passes add; ``quiet``: ORT's warnings off (it warns that a saved "all"
    graph is host-specific, which is the point of saving it)."""
    disable_telemetry()
    import onnxruntime as ort
    if level not in ORT_LEVELS:
        raise ValueError(f"level must be one of {ORT_LEVELS}, got {level!r}")
    so = session_options(threads, spin)
    if level == "extended":
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    if optimized_to is not None:
        so.optimized_model_filepath = str(optimized_to)
    if quiet:
        so.log_severity_level = 3
    src = model if isinstance(model, (bytes, bytearray)) else str(model)
    return ort.InferenceSession(src, sess_options=so, providers=["CPUExecutionProvider"])


def open_artifact(art: Artifact, threads: int | None = None, spin: bool = True) -> Session:
    disable_telemetry()   # ONNX Runtime's own telemetry reads it when its environment is created
    import onnxruntime as ort
    data = art.read_verified()
    external = None if art.record is None else art.record.extra("external_data")
    if external is None:   # not recorded by the exporter (or a bare file): look inside
        external = check_external_data(art.path, load_onnx_proto(art.path, data))
    if external:
        raise BadInput(f"{art.path}: ONNX external data ({', '.join(external)}) is not loaded by drift-edge; "
                       "export without external data (models under 2 GB never need it)")
    try:
        sess = ort.InferenceSession(data, sess_options=session_options(threads, spin),
                                    providers=["CPUExecutionProvider"])
    except Exception as e:  # noqa: BLE001 - ORT raises its own Fail/InvalidGraph types
        raise BadInput(f"{art.path}: ONNX Runtime cannot load it: {reason_line(e)}") from None
    del data
    inputs = sess.get_inputs()
    if len(inputs) != 1:
        raise BadInput(f"{art.path}: expected one input, the model has {len(inputs)}")
    name, out = inputs[0].name, sess.get_outputs()[0].name
    opts = sess.get_session_options()
    info = {"threads_in_force": opts.intra_op_num_threads or None, "interop_threads": opts.inter_op_num_threads,
            "spinning": opts.get_session_config_entry("session.intra_op.allow_spinning") == "1",
            "providers": sess.get_providers(), "execution_precision": art.precision,
            "input_shape": list(inputs[0].shape),
            "embedded_metadata": sess.get_modelmeta().custom_metadata_map.get(ONNX_METADATA_KEY)}

    def run(x):
        return sess.run([out], {name: x})[0]
    return Session(run, info)
