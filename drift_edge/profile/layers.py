"""Map the nodes a runtime executed back to the model's own layers.

The export's ONNX graph knows, for every node, the PyTorch module it came from
(:func:`drift_edge.backends.onnx_graph.module_path`: the dynamo exporter's name scopes, or the weight's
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

from ..backends.onnx_graph import compute_nodes, module_path

#: streams of the paper's architectures: module prefix -> name in the tables
STREAMS = {"enc_x": "raw", "enc_r": "ratio"}
FRONT_END = ("norm_raw", "ratios", "norm_ratio")
UNMAPPED = "(unmapped)"
#: the group order of the tables (a stage group sorts by stream, then stage)
_ORDER = ("front-end", "raw stem", "raw stage", "ratio stem", "ratio stage", "differential", "pool", "head")
_MARKS = (re.compile(r"(_token_\d+)+$"), re.compile(r"_nchwc$"), re.compile(r"(_output_0)?$"),
          re.compile(r"^fused "))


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


def _candidates(name: str) -> list[str]:
    """``name`` and the names it may have had in the export's graph: before OpenVINO's ``/...``
    suffix, without ONNX Runtime's ``_token_N`` / ``_nchwc`` marks."""
    cands = [name, name.split("/")[0]]
    for mark in _MARKS:
        cands += [mark.sub("", c) for c in list(cands)]
    return cands


@dataclass
class LayerMap:
    """Node and tensor names of an export's ONNX graph(s) -> module path; compute nodes' MACs."""
    nodes: dict[str, str] = field(default_factory=dict)
    tensors: dict[str, str] = field(default_factory=dict)
    compute: dict[str, dict] = field(default_factory=dict)
    #: the eager model's Conv2d / Linear calls in order, ``(path, MACs)`` (:func:`eager_compute_order`)
    order: list[tuple[str, int]] = field(default_factory=list)
    #: output tensor of a compute node, or of an activation / residual add, -> the one compute node
    #: it comes from or can be fused into (ONNX Runtime names an NCHWc convolution after the tensor
    #: it, or its fused ReLU, writes)
    fused_into: dict[str, str] = field(default_factory=dict)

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
        self._add_fusions(graph, producer)

    def _add_fusions(self, graph, producer: dict) -> None:
        """``fused_into`` for each BatchNormalization/Relu/Clip/Add output whose inputs come (through BatchNormalization)
        from exactly one compute node: the convolution a runtime would fuse it into. Two candidate
        convolutions (a downsampling block's residual add) say nothing."""
        def conv_of(tensor: str) -> set[str]:
            p = producer.get(tensor)
            while p is not None and p.op_type == "BatchNormalization":
                p = producer.get(p.input[0])
            return {p.name} if p is not None and p.name in self.compute else set()

        for n in graph.node:
            if n.name in self.compute and n.output:       # a convolution named after its own output
                self.fused_into.setdefault(n.output[0], n.name)
                continue
            if n.op_type not in ("Relu", "Clip", "Add", "Sum", "BatchNormalization") or not n.output:
                continue
            ins = n.input[:1] if n.op_type == "BatchNormalization" else [i for i in n.input if i]
            found = set().union(*(conv_of(i) for i in ins))
            src = producer.get(n.input[0]) if n.input else None
            if not found and n.op_type in ("Relu", "Clip") and src is not None and src.op_type in ("Add", "Sum"):
                found = set().union(*(conv_of(i) for i in src.input if i))     # Conv + Add + ReLU, fused
            if len(found) == 1:
                self.fused_into.setdefault(n.output[0], found.pop())

    def _lookup(self, name: str) -> str:
        cands = _candidates(name)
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
            for c in _candidates(n):
                if c in self.compute:
                    return self.compute[c]["macs"]
        for n in (name, *names):         # named after the tensor of the activation it fused
            for c in _candidates(n):
                if c in self.fused_into:
                    return self.compute[self.fused_into[c]]["macs"]
        return None

    def layer_macs(self) -> dict[str, int]:
        """Multiply-adds per layer (:func:`layer_of`) of the graph's compute nodes."""
        out: dict[str, int] = {}
        for c in self.compute.values():
            layer = layer_of(c["path"])
            out[layer] = out.get(layer, 0) + int(c["macs"] or 0)
        return out


#: torch op names (namespace stripped) that are a convolution or linear layer, and those of pooling
_TORCH_COMPUTE = re.compile(r"^(_?convolution|conv\d?d(_relu|_add|_add_relu)?|linear(_relu|_dynamic)?|addmm|mm|matmul)$")
_TORCH_POOL = ("adaptive_avg_pool2d", "mean", "flatten", "avg_pool2d")
_BLOCK_TAIL = ("add", "add_", "add_relu", "relu", "relu_", "dequantize")


def torch_is_compute(op: str) -> bool:
    return bool(_TORCH_COMPUTE.match(op.split("::")[-1]))


def eager_compute_order(model, example) -> list[tuple[str, int]]:
    """``(module path, MACs)`` of each ``Conv2d`` / ``Linear`` of ``model(example)`` in call order
    (the forward hooks of :func:`drift_edge.backends.torch_macs.float_module_macs` record them in
    that order): what the k-th convolution or linear op of a traced module was."""
    from ..backends.torch_macs import float_module_macs
    return list(float_module_macs(model, example).items())


def order_paths(ops: list[str], compute: list[str]) -> list[str]:
    """Module paths of ops in execution order, from the eager model's compute calls in order
    (``compute``): the k-th compute op is ``compute[k]``. A run of other ops between two compute
    ops belongs to the first one's layer (a block's add and ReLU), unless the second one starts
    another part of the model: then to the front-end before a stream's stem, to the pooling for
    pooling ops, else to the part that starts (the differential branch's |F_X - F_R|, the head's
    concatenation). Ops after the last compute op: pooling or the head."""
    kinds = [torch_is_compute(op) for op in ops]
    comp_idx = [i for i, c in enumerate(kinds) if c]
    out = [""] * len(ops)
    for i, c in zip(comp_idx, range(len(comp_idx))):
        out[i] = compute[c] if c < len(compute) else ""
    bounds = [-1, *comp_idx, len(ops)]
    for a, b in zip(bounds, bounds[1:]):
        before = out[a] if a >= 0 else ""
        after = out[b] if b < len(ops) else ""
        top_a, top_b = before.split(".")[0], after.split(".")[0]
        tail = a + 1        # a block's closing ops (residual add, ReLU, dequantise) stay with it
        closed = False      # an add after the block's ReLU starts something else (the ratios' + eps)
        while before and tail < b and ops[tail].split("::")[-1] in _BLOCK_TAIL:
            short = ops[tail].split("::")[-1]
            if closed and short.startswith("add"):
                break
            closed = closed or short.startswith("relu")
            tail += 1
        for i in range(a + 1, b):
            short = ops[i].split("::")[-1]
            if short in _TORCH_POOL:
                out[i] = "pool"
            elif before and (top_a == top_b or i < tail):
                out[i] = before
            elif after and top_b in STREAMS and after.split(".")[1:2] == ["stem"]:
                out[i] = "ratios" if top_b == "enc_r" else "norm_raw"
            elif after:
                out[i] = after
            else:
                out[i] = "head" if before else "norm_raw"
    return out
