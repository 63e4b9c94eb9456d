"""OpenVINO IR files: write ``model.xml`` + ``model.bin`` with the drift-edge metadata inside, read
the metadata back (stdlib XML only, no openvino, nothing compiled) and verify the weights file.

An IR is two files. The ``.xml`` names no ``.bin``: OpenVINO's reader takes the ``.xml`` path with
its suffix swapped, so both are written under temporary names in a private folder beside the
target and renamed into place (``.bin`` first, ``.xml`` last). The ``.xml`` embeds, in its
``rt_info``:

- ``drift_edge``: the same metadata JSON document the TorchScript and ONNX artifacts carry
  (input spec, ratio pairs, eps, normalisation, class names, precision, ...), so the ``.xml``
  alone is enough to deploy;
- ``drift_edge_weights``: name, size and sha256 of its ``.bin``, so the pair is verified from
  the ``.xml`` (whose own sha256 the manifest records) even without a manifest.

Weights are stored in fp32 (``compress_to_fp16=False``; OpenVINO's default would halve them to fp16).
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from ...errors import BadInput
from ...fileio import publish, sha256_file
from ...telemetry import disable_telemetry
from .availability import reason_of

METADATA_KEY = "drift_edge"
WEIGHTS_KEY = "drift_edge_weights"
IR_NAMES = {"fp32": "model.xml", "int8-static": "model.int8-static.xml"}


def bin_path(xml_path: str | os.PathLike) -> Path:
    """The weights file OpenVINO reads with ``xml_path``."""
    return Path(xml_path).with_suffix(".bin")


def convert_onnx(onnx_path: str | os.PathLike):
    """``openvino.convert_model`` of an ONNX file (the validated fp32 export) -> ``openvino.Model``."""
    disable_telemetry()
    import openvino as ov
    onnx_path = Path(onnx_path)
    if not onnx_path.is_file():
        raise FileNotFoundError(f"ONNX model not found: {onnx_path}")
    from ...artifacts import check_external_data
    check_external_data(onnx_path)  # refuse external data outside the model's folder before OpenVINO reads it
    try:
        return ov.convert_model(str(onnx_path))
    except Exception as e:  # noqa: BLE001 - OVC raises its own error types
        raise BadInput(f"{onnx_path}: OpenVINO cannot convert it: {reason_of(e)}") from None


def convert_to_ir(onnx_path: str | os.PathLike, out_dir: str | os.PathLike, metadata: dict, *,
                  name: str = IR_NAMES["fp32"]) -> dict:
    """Convert the fp32 ONNX export to IR ``out_dir/name`` (+ ``.bin``) with ``metadata`` embedded.

    Returns ``{"xml": Path, "bin": Path, "xml_sha256", "xml_bytes", "bin_sha256", "bin_bytes"}``."""
    return save_ir(convert_onnx(onnx_path), Path(out_dir) / name, metadata)


def save_ir(model, xml_path: str | os.PathLike, metadata: dict) -> dict:
    """Write ``model`` (an ``openvino.Model``; not modified) as ``xml_path`` + ``.bin`` atomically,
    fp32 weights, ``metadata`` and the ``.bin``'s sha256 in ``rt_info``. Returns the paths and hashes."""
    import openvino as ov
    xml_path = Path(xml_path)
    if xml_path.suffix != ".xml":
        raise BadInput(f"an OpenVINO IR path must end in .xml, got {xml_path.name}")
    xml_path.parent.mkdir(parents=True, exist_ok=True)
    model = model.clone()
    model.set_rt_info(json.dumps(metadata, sort_keys=True), [METADATA_KEY])
    tmp = Path(tempfile.mkdtemp(prefix=f".{xml_path.stem}.ir-", dir=xml_path.parent))
    try:
        t_xml, t_bin = tmp / "model.xml", tmp / "model.bin"
        ov.save_model(model, str(t_xml), compress_to_fp16=False)
        digest, size = sha256_file(t_bin), t_bin.stat().st_size
        model.set_rt_info(json.dumps({"path": bin_path(xml_path).name, "sha256": digest, "bytes": size},
                                     sort_keys=True), [WEIGHTS_KEY])
        ov.save_model(model, str(t_xml), compress_to_fp16=False)  # same weights, now with their hash inside
        if sha256_file(t_bin) != digest:
            raise RuntimeError("openvino.save_model wrote different weights on a second save; cannot embed their hash")
        publish(t_bin, t_xml)
        final_bin = bin_path(xml_path)
        os.replace(t_bin, final_bin)
        os.replace(t_xml, xml_path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"xml": xml_path, "bin": final_bin, "xml_sha256": sha256_file(xml_path),
            "xml_bytes": xml_path.stat().st_size, "bin_sha256": digest, "bin_bytes": size}


# ---------------------------------------------------------------- reading back, no openvino needed
def _rt_info(xml_path: Path) -> ET.Element:
    if not xml_path.is_file():
        raise FileNotFoundError(f"OpenVINO IR {xml_path} does not exist")
    from ...artifacts import parse_ir_xml      # the one IR XML reader (refuses DTDs and entities)
    rt = parse_ir_xml(xml_path).find("rt_info")
    if rt is None:
        raise BadInput(f"{xml_path}: no rt_info section; not written by drift-edge")
    return rt


def _rt_json(rt: ET.Element, key: str, xml_path: Path) -> dict:
    el = rt.find(key)
    if el is None or el.get("value") is None:
        raise BadInput(f"{xml_path}: no embedded drift-edge metadata (rt_info[{key!r}])")
    try:
        value = json.loads(el.get("value"))
    except json.JSONDecodeError:
        raise BadInput(f"{xml_path}: embedded rt_info[{key!r}] is not valid JSON") from None
    if not isinstance(value, dict):
        raise BadInput(f"{xml_path}: embedded rt_info[{key!r}] is not a JSON object")
    return value


def read_ir_metadata(xml_path: str | os.PathLike) -> dict:
    """The drift-edge metadata embedded in an IR ``.xml``, read without OpenVINO and without compiling."""
    xml_path = Path(xml_path)
    meta = _rt_json(_rt_info(xml_path), METADATA_KEY, xml_path)
    if "input" not in meta or "class_names" not in meta:
        raise BadInput(f"{xml_path}: embedded metadata lacks the input spec or class names")
    return meta


def read_ir_weights_info(xml_path: str | os.PathLike) -> dict:
    """``{"path", "sha256", "bytes"}`` of the ``.bin`` as recorded inside the ``.xml``."""
    xml_path = Path(xml_path)
    return _rt_json(_rt_info(xml_path), WEIGHTS_KEY, xml_path)


def verify_ir_weights(xml_path: str | os.PathLike) -> Path:
    """The ``.bin`` beside ``xml_path`` must have the size and sha256 its ``.xml`` records; returns its path.

    Raises ``artifacts.IntegrityError`` on a size/sha256 mismatch, ``BadInput`` if the ``.xml``
    carries no weights record or they resolve outside its folder."""
    from ...artifacts import IntegrityError
    xml_path = Path(xml_path)
    info = read_ir_weights_info(xml_path)
    weights = bin_path(xml_path)  # what OpenVINO will read; a renamed pair is fine, the hash decides
    if not weights.is_file():
        raise FileNotFoundError(f"{xml_path}: weights file {weights.name} does not exist "
                                f"(written as {info.get('path')!r})")
    base = xml_path.resolve().parent
    if not weights.resolve().is_relative_to(base):
        raise BadInput(f"{xml_path}: weights {weights.name} resolve outside the IR's folder; refused")
    if weights.stat().st_size != info.get("bytes"):
        raise IntegrityError(f"{weights}: size {weights.stat().st_size} != {info.get('bytes')} bytes recorded in "
                             f"{xml_path.name}; the weights were modified or truncated, re-export")
    got = sha256_file(weights)
    if got != info.get("sha256"):
        raise IntegrityError(f"{weights}: sha256 {got[:12]}... does not match {str(info.get('sha256'))[:12]}... "
                             f"recorded in {xml_path.name}; refusing to load it")
    return weights
