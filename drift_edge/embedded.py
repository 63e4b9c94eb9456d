"""What an artifact file declares, read without loading it into a runtime: the drift-edge
metadata embedded in each format (ONNX ``metadata_props``, TorchScript and ``.pt2`` zip members,
OpenVINO ``rt_info``; a plugin's own reader), an OpenVINO IR's XML parsed with DTDs and entities
refused, an ONNX model proto (``onnx`` imported lazily; the slim deploy install has none) and the
external-data files an ONNX graph names. Standard library only at import."""
from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

from .catalog import info as backend_info
from .catalog import suffix_runtime
from .errors import BadInput
from .records import is_int

TS_EXTRA_FILE = "drift_edge.json"        # TorchScript ``_extra_files`` name
ONNX_METADATA_KEY = "drift_edge"         # ONNX ``metadata_props`` key
OPENVINO_RT_KEY = "drift_edge"           # OpenVINO IR ``rt_info`` key
PT2_METADATA_FILE = "drift_edge.json"    # file inside an AOTInductor ``.pt2`` package (a zip)

def runtime_of(path: str | os.PathLike) -> str:
    """The runtime of an artifact file, by its suffix (:func:`drift_edge.catalog.suffix_runtime`)."""
    suffix = Path(path).suffix
    known = suffix_runtime(suffix)
    if suffix not in known:
        raise BadInput(f"{path}: unknown artifact type {suffix or '(no suffix)'!r}; expected one of "
                       + ", ".join(sorted(known)))
    return known[suffix]



def read_metadata(path: str | os.PathLike) -> dict:
    """The drift-edge metadata embedded in an artifact, read without loading it into a runtime."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"artifact {path} does not exist")
    rt = runtime_of(path)
    if rt in ("torchscript", "pt2"):
        raw = _zip_member(path, TS_EXTRA_FILE if rt == "torchscript" else PT2_METADATA_FILE)
    elif rt == "openvino":
        raw = _openvino_rt_info(path)
    elif rt == "executorch" or not backend_info(rt).builtin:   # a plugin, ExecuTorch: the backend reads its format
        import importlib
        raw = importlib.import_module(backend_info(rt).module).read_metadata(path)
    else:
        props = {p.key: p.value for p in load_onnx_proto(path).metadata_props}
        if ONNX_METADATA_KEY not in props:
            raise BadInput(f"{path}: no embedded drift-edge metadata (metadata_props[{ONNX_METADATA_KEY!r}])")
        raw = props[ONNX_METADATA_KEY]
    try:
        meta = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError, TypeError):
        raise BadInput(f"{path}: embedded metadata is not valid JSON") from None
    spec = meta.get("input") if isinstance(meta, dict) else None
    shape = spec.get("shape") if isinstance(spec, dict) else None
    names = meta.get("class_names") if isinstance(meta, dict) else None
    if not (isinstance(shape, list) and len(shape) == 4 and all(is_int(s) and s > 0 for s in shape[1:])
            and isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise BadInput(f"{path}: embedded metadata lacks a valid input spec ([N, bands, H, W]) or class names")
    return meta


def _zip_member(path: Path, name: str) -> bytes:
    try:
        with zipfile.ZipFile(path) as z:
            names = [n for n in z.namelist() if n == name or n.endswith(f"/{name}")]
            if not names:
                raise BadInput(f"{path}: no embedded drift-edge metadata ({name})")
            info = z.getinfo(names[0])
            if info.file_size > 16 << 20:
                raise BadInput(f"{path}: embedded metadata of {info.file_size} bytes is implausibly large")
            return z.read(names[0])
    except (zipfile.BadZipFile, OSError, EOFError, KeyError) as e:
        raise BadInput(f"{path}: corrupt or not a zip archive ({type(e).__name__})") from None


class _DeclarationRefused(Exception):
    pass


class _RootReached(Exception):
    pass


def _refuse_declarations(source) -> None:
    """Scan the prolog of ``source`` (a path or a binary file) with expat up to the root element: a
    document type or entity declaration (only allowed there) raises :class:`_DeclarationRefused` as
    the parser meets it."""
    from xml.parsers import expat

    def refuse(*_):
        raise _DeclarationRefused

    def root(*_):
        raise _RootReached

    p = expat.ParserCreate()
    p.StartDoctypeDeclHandler = refuse
    p.EntityDeclHandler = refuse
    p.StartElementHandler = root
    try:
        if hasattr(source, "read"):
            p.ParseFile(source)
        else:
            with open(source, "rb") as f:
                p.ParseFile(f)
    except _RootReached:
        pass


def parse_ir_xml(path: str | os.PathLike, data: bytes | None = None):
    """The root ``<net>`` element of an OpenVINO IR ``.xml`` (its ``data`` where given, the bytes
    already read and verified), parsed without OpenVINO: the one reader of IR XML (metadata,
    weights record, census). A document type or entity declaration (an IR never has one; entities
    are how XML bombs expand) is refused as the parser meets it, however long a comment precedes
    it, before the document is parsed. BadInput on anything not an IR."""
    import io
    import xml.etree.ElementTree as ET
    from xml.parsers import expat
    path = Path(path)
    if data is None and not path.is_file():
        raise BadInput(f"OpenVINO IR {path} does not exist")
    try:
        _refuse_declarations(path if data is None else io.BytesIO(data))
        root = ET.parse(path if data is None else io.BytesIO(data)).getroot()
    except _DeclarationRefused:
        raise BadInput(f"{path}: declares a DTD/entities, which an OpenVINO IR never does; refused") from None
    except (ET.ParseError, expat.ExpatError, OSError, UnicodeDecodeError) as e:
        raise BadInput(f"{path}: corrupt or not an OpenVINO IR ({type(e).__name__})") from None
    if root.tag != "net":
        raise BadInput(f"{path}: not an OpenVINO IR (root element <{root.tag}>, expected <net>)")
    return root


def _openvino_rt_info(path: Path) -> str:
    """``<rt_info><drift_edge value="..."/></rt_info>`` of an IR ``.xml``, without OpenVINO."""
    node = parse_ir_xml(path).find(f"rt_info/{OPENVINO_RT_KEY}")
    if node is None or node.get("value") is None:
        raise BadInput(f"{path}: no embedded drift-edge metadata (rt_info/{OPENVINO_RT_KEY})")
    return node.get("value")


def load_onnx_proto(path: Path, data: bytes | None = None):
    try:
        import onnx
    except ModuleNotFoundError:   # the slim deploy install (drift-edge-runtime) ships no onnx
        raise BadInput(f"{path}: reading an ONNX file without its export folder needs the onnx package (its "
                       "metadata and external-data references are checked with it): load the export folder or "
                       "its manifest.json, which carries both, or `pip install onnx`") from None
    try:
        if data is not None:
            return onnx.load_from_string(data)
        return onnx.load(str(path), load_external_data=False)
    except Exception as e:  # noqa: BLE001 - protobuf DecodeError and friends
        raise BadInput(f"{path}: corrupt or not an ONNX model ({type(e).__name__})") from None
