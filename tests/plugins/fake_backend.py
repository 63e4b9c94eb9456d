"""A backend from outside drift-edge, for tests: runtime ``fakert``, format ``fake``, files ``.fake``.

Its file is an ONNX model under another suffix, and it runs through ONNX Runtime: what is fake is
the name, not the arithmetic, so parity, latency and the report are real. Nothing of drift-edge
knows it: it is found through ``DRIFT_EDGE_BACKENDS=fake_backend`` (drift_edge.catalog), as a
vendor backend would be. Each function is the Backend or Builder protocol's
(drift_edge.backends.base); the runtime is imported only when a file is exported or opened.
"""
from __future__ import annotations

import os
from pathlib import Path

from drift_edge.catalog import BackendInfo

BACKEND = BackendInfo(runtime="fakert", module=__name__, precisions=("fp32",),
                      label="FakeRT (ONNX Runtime under another name)", suffixes=(".fake",), format="fake",
                      artifacts={"fp32": "model.fake"})
RUNTIME = BACKEND.runtime
PRECISIONS = BACKEND.precisions
METADATA_KEY = "drift_edge"


#: no int8 (the Builder protocol's ``int8 = None``)
int8 = None


def export_fp32(job, path) -> dict:
    """Write ``path`` (ONNX bytes, drift-edge's metadata embedded); the record's own fields.
    ``job``: the export job (drift_edge.backends.base.ExportJob: model, example, metadata). Where
    the export already wrote and validated ``model.onnx`` beside it, that graph is carried over (as
    OpenVINO converts it); else the model is exported here. Either way it is validated again."""
    import shutil
    onnx_beside = Path(path).with_name("model.onnx")
    if onnx_beside.is_file():
        shutil.copyfile(onnx_beside, path)
        return {"fake": {"carrier": "onnx", "from": "model.onnx"}}
    from drift_edge.backends.onnxruntime.export import export_onnx
    tmp = Path(path).with_name(Path(path).name + ".tmp.onnx")
    try:
        rec = export_onnx(job.model, tmp, job.example, job.metadata_json)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return {"exporter": rec.get("exporter"), "opset": rec.get("opset"), "fake": {"carrier": "onnx"}}


def read_metadata(path) -> str:
    from drift_edge.artifacts import load_onnx_proto
    from drift_edge.errors import BadInput
    props = {p.key: p.value for p in load_onnx_proto(Path(path)).metadata_props}
    if METADATA_KEY not in props:
        raise BadInput(f"{path}: no embedded drift-edge metadata")
    return props[METADATA_KEY]


def _session(data, threads):
    import numpy as np

    from drift_edge.backends.base import Session
    from drift_edge.backends.onnxruntime.session import file_session
    sess = file_session(data, threads)
    name = sess.get_inputs()[0].name

    def run(x):
        return sess.run(None, {name: np.ascontiguousarray(x, dtype=np.float32)})[0]
    return Session(run, {"runtime": RUNTIME, "threads_in_force": threads, "carrier": "onnxruntime",
                         "input_shape": list(sess.get_inputs()[0].shape), "execution_precision": "fp32",
                         "embedded_metadata": sess.get_modelmeta().custom_metadata_map.get(METADATA_KEY)})


def file_session(path, threads=None):
    return _session(Path(path).read_bytes(), threads)


def open_artifact(art, threads=None, spin=True):
    return _session(art.read_verified(), threads)
