"""Map the nodes a runtime executed back to the model's own layers.

The export's ONNX graph knows, for every node, the PyTorch module it came from
(:func:`drift_edge.quantize.census.module_path`: the dynamo exporter's name scopes, or the weight's
name for a convolution whose BatchNorm was folded). Runtimes rename and fuse: ONNX Runtime's
optimiser adds ``_token_N`` to a quantised node's name, names NCHWc convolutions after their
output tensor (``relu_15_nchwc``) and inserts reorders; OpenVINO keeps the IR's names, fuses
layers into one (``originalLayersNames``) and names a reorder after its two ends. A node is
resolved by its own name, then its name cleaned of those marks, then the tensors it reads and
writes, then its neighbours (a reorder or quantise/dequantise node belongs to the layer it feeds).

A module path becomes a *layer* (a residual block, a stem, the differential branch, the head) and
a *group* (an encoder stage of one stream, the band-ratio front-end, the differential branch, the
pooling, the head), so the fp32 and int8 rows of the same layer line up across runtimes.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import onnx

from ..quantize.census import compute_nodes, module_path

#: streams of the paper's architectures: module prefix -> name in the tables
STREAMS = {"enc_x": "raw", "enc_r": "ratio"}
FRONT_END = ("norm_raw", "ratios", "norm_ratio")
UNMAPPED = "(unmapped)"
#: the group order of the tables (a stage group sorts by stream, then stage)
_ORDER = ("front-end", "raw stem", "raw stage", "ratio stem", "ratio stage", "differential", "pool", "head")
_MARKS = (re.compile(r"(_token_\d+)+$"), re.compile(r"_nchwc$"), re.compile(r"(_output_0)?$"))


def layer_of(path: str) -> str:
    """``enc_x.stages.1.0.residual.3`` -> ``raw stage 2 block 1``; ``ratios`` -> ``front-end ratios``."""
    parts = path.split(".") if path else []
    if not parts:
        return UNMAPPED
    head = parts[0]
    if head in STREAMS:
        stream = STREAMS[head]
        if len(parts) > 1 and parts[1] == "stem":
            return f"{stream} stem"
        if len(parts) > 2 and parts[1] == "stages" and parts[2].isdigit():
            block = f" block {int(parts[3]) + 1}" if len(parts) > 3 and parts[3].isdigit() else ""
            return f"{stream} stage {int(parts[2]) + 1}{block}"
        return stream
    if head in FRONT_END:
        return f"front-end {head}"
    if head == "diff":
        return "differential"
    if head in ("pool", "head"):
        return head
    return head


def group_of(layer: str) -> str:
    """``raw stage 2 block 1`` -> ``raw stage 2``; ``front-end ratios`` -> ``front-end``."""
    if layer.startswith("front-end"):
        return "front-end"
    m = re.match(r"^(\w+ stage \d+)", layer)
    return m.group(1) if m else layer


def group_key(group: str) -> tuple:
    for i, prefix in enumerate(_ORDER):
        if group.startswith(prefix):
            m = re.search(r"(\d+)$", group)
            return (i, int(m.group(1)) if m else 0)
    return (len(_ORDER), group)


@dataclass
class LayerMap:
    """Node and tensor names of an export's ONNX graph(s) -> module path; compute nodes' MACs."""
    nodes: dict[str, str] = field(default_factory=dict)
    tensors: dict[str, str] = field(default_factory=dict)
    compute: dict[str, dict] = field(default_factory=dict)

    @classmethod
    def from_onnx(cls, *models: onnx.ModelProto) -> LayerMap:
        lm = cls()
        for model in models:
            lm._add(model)
        return lm

    def _add(self, model: onnx.ModelProto) -> None:
        graph = model.graph
        consumers: dict[str, list] = {}
        for n in graph.node:
            for i in n.input:
                consumers.setdefault(i, []).append(n)
        paths = {n.name: module_path(n) for n in graph.node}
        producer = {o: n for n in graph.node for o in n.output}
        # quantise/dequantise and other unnamed nodes: the layer they feed, else the one feeding them
        for _ in range(3):
            for n in graph.node:
                if paths[n.name]:
                    continue
                near = [paths.get(c.name) for o in n.output for c in consumers.get(o, [])]
                near += [paths.get(producer[i].name) for i in n.input if i in producer]
                paths[n.name] = next((p for p in near if p), "")
        for n in graph.node:
            if paths[n.name]:
                self.nodes.setdefault(n.name, paths[n.name])
                for o in n.output:
                    self.tensors.setdefault(o, paths[n.name])
        for name, c in compute_nodes(model).items():
            self.compute.setdefault(name, {**c, "path": c["path"] or paths.get(name, "")})

    def _lookup(self, name: str) -> str:
        cands = [name, name.split("/")[0]]
        for mark in _MARKS:
            cands += [mark.sub("", c) for c in list(cands)]
        for c in cands:
            if c in self.nodes:
                return self.nodes[c]
        for c in cands:
            if c in self.tensors:
                return self.tensors[c]
        return ""

    def resolve(self, name: str, names=(), tensors=()) -> str:
        """The module path of an executed node: by ``name``, then the IR layers it fused
        (``names``), then the tensors it reads/writes (``tensors``); '' when none is known."""
        for n in (name, *names):
            p = self._lookup(n)
            if p:
                return p
        for t in tensors:
            p = self.tensors.get(t) or self._lookup(t)
            if p:
                return p
        return ""

    def macs_of(self, name: str, names=()) -> int | None:
        """MACs of the compute node an executed node is (by name, cleaned, or a fused IR name)."""
        for n in (name, *names):
            cands = [n, n.split("/")[0]]
            for mark in _MARKS:
                cands += [mark.sub("", c) for c in list(cands)]
            for c in cands:
                if c in self.compute:
                    return self.compute[c]["macs"]
        return None

    def layer_macs(self) -> dict[str, int]:
        """Multiply-adds per layer (:func:`layer_of`) of the graph's compute nodes."""
        out: dict[str, int] = {}
        for c in self.compute.values():
            layer = layer_of(c["path"])
            out[layer] = out.get(layer, 0) + int(c["macs"] or 0)
        return out
