"""ONNX Runtime's build verbs (:class:`drift_edge.backends.base.Builder`): the fp32 ONNX (dynamo
exporter, BatchNorm folded: :mod:`.export`), its embedded metadata, the file session that deploys
(:func:`.session.file_session` behind a :class:`~drift_edge.backends.base.Session`), its int8
variants (:mod:`.variants`: dynamic and static QDQ along the one ladder) and what every record of
an ONNX file states (``external_data``)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base import Session

RUNTIME = "onnxruntime"


def export_fp32(job, path: Path) -> dict:
    from .export import export_onnx
    return export_onnx(job.model, path, job.example, job.metadata_json, opset=job.option("opset"))


def read_metadata(path) -> str | None:
    from ...artifacts import ONNX_METADATA_KEY, load_onnx_proto
    props = {p.key: p.value for p in load_onnx_proto(Path(path)).metadata_props}
    return props.get(ONNX_METADATA_KEY)


def file_session(path, threads: int | None = None) -> Session:
    """The ONNX file opened with the options that deploy (:func:`.session.session_options`)."""
    from ...artifacts import ONNX_METADATA_KEY
    from .session import file_session as ort_session
    sess = ort_session(path, threads)
    inp, out = sess.get_inputs()[0], sess.get_outputs()[0]
    opts = sess.get_session_options()

    def run(x):
        return sess.run([out.name], {inp.name: np.ascontiguousarray(x, dtype=np.float32)})[0]
    return Session(run, {"threads_in_force": opts.intra_op_num_threads or None,
                         "interop_threads": opts.inter_op_num_threads,
                         "spinning": opts.get_session_config_entry("session.intra_op.allow_spinning") == "1",
                         "providers": sess.get_providers(), "input_shape": list(inp.shape),
                         "embedded_metadata": sess.get_modelmeta().custom_metadata_map.get(ONNX_METADATA_KEY)})


def int8(job) -> list[dict]:
    from .variants import int8_records
    return int8_records(job, RUNTIME)


def describe(path) -> dict:
    """What every record of an ONNX file states: the external data files it names (none loads)."""
    from ...artifacts import check_external_data
    return {"external_data": check_external_data(Path(path))}
