"""Every list of runtimes (report order and labels, plot markers and colours, export formats, the
profiler's runtimes) is a field of the catalog's backend info (#38): a built-in runtime is known
to all of them, ExecuTorch included, and none keeps a list of its own."""
from __future__ import annotations

from drift_edge import catalog
from drift_edge.export import options
from drift_edge.profile import run as prun
from drift_edge.report.merge import variant_key, variant_label


def test_every_builtin_runtime_has_its_place_marker_and_colours():
    infos = [catalog.info(rt) for rt in catalog.BUILTIN_RUNTIMES]
    orders = [i.order for i in infos]
    assert len(set(orders)) == len(orders)                       # one place each
    assert len({i.marker for i in infos}) == len(infos)          # one marker each
    for i in infos:
        assert set(i.colors) == set(i.precisions), i.runtime


def test_executorch_is_built_in_everywhere():
    assert "executorch" in options.FORMATS
    assert "executorch" not in options.DEFAULT_FORMATS          # a .pte for Arm is opt-in
    assert catalog.marker("executorch") != "o"
    assert variant_label("executorch", "fp32") == "ExecuTorch + XNNPACK (.pte) fp32"
    assert "executorch" in prun.PROFILED and "pt2" not in prun.PROFILED
    assert catalog.not_profiled_reason("pt2")


def test_report_order_is_the_catalogs():
    shown = sorted([(rt, "fp32") for rt in catalog.BUILTIN_RUNTIMES], key=lambda k: variant_key(*k))
    assert [rt for rt, _ in shown] == catalog.ordered(catalog.BUILTIN_RUNTIMES)
    assert [rt for rt, _ in shown][:5] == ["torch", "torchscript", "pt2", "onnxruntime", "openvino"]
    # a runtime no backend has comes after every known one
    assert variant_key("nosuchrt", "fp32") > variant_key("executorch", "int8-static")
