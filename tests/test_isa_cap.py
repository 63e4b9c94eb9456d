"""The ``isa_sensitive`` tests once more with the libraries that can be capped held at AVX2, so that a
host with AVX-512, VNNI or AMX also runs the kernels an AVX2 host runs (and an AVX2 host checks that
nothing above AVX2 ran).

What can be capped, set before the library is loaded (a fresh process):

- ATen's vectorised kernels and inductor's vector ISA (pt2): ``ATEN_CPU_CAPABILITY=avx2``, read back by
  ``torch.backends.cpu.get_cpu_capability()``;
- oneDNN, torch's and the one in OpenVINO's CPU plugin: ``ONEDNN_MAX_CPU_ISA=AVX2`` (oneDNN's "CPU
  Dispatcher Control"; OpenVINO's int8 convolutions of edge DRIFT go from ``brgconv_avx512_I8`` to
  ``jit_avx2_I8`` on an Ice Lake Xeon, DESIGN.md section 2);
- FBGEMM (torch's x86 quantised engine, TorchScript int8): ``FBGEMM_ENABLE_INSTRUCTIONS=AVX2``;
- MKL (torch's float GEMM): ``MKL_ENABLE_INSTRUCTIONS=AVX2``.

ONNX Runtime's MLAS picks its kernels from CPUID when the library loads and reads no variable for it
(only build-time switches), and XNNPACK (ExecuTorch) likewise: those run the host's best kernels in
the re-run too. drift_edge's own reading of the host is capped with them (tests/conftest.py), so its
host-class choices are the AVX2 ones.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CAPS = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "DNNL_MAX_CPU_ISA": "AVX2",
        "FBGEMM_ENABLE_INSTRUCTIONS": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
ISA_CAP_ENV = "DRIFT_EDGE_TEST_ISA_CAP"      # what tests/conftest.py reads to cap drift_edge's view of the host
X86 = platform.machine().lower() in ("x86_64", "amd64")
CAPPED = os.environ.get(ISA_CAP_ENV) == "avx2"


def _above_avx2(kernel: str) -> bool:
    k = kernel.lower()
    return "avx512" in k or "amx" in k or "avx10" in k


@pytest.mark.isa_sensitive
def test_the_isa_cap_is_in_force():
    """Inside the capped re-run only: every cap took effect in this process (or, for torch's oneDNN,
    in a child with the same environment), and drift_edge reads an AVX2 host."""
    if not CAPPED:
        pytest.skip(f"checks the capped re-run of test_isa_cap.py ({ISA_CAP_ENV}=avx2)")
    import numpy as np
    import torch

    from drift_edge import hostinfo
    assert {k: os.environ.get(k) for k in CAPS} == CAPS
    assert torch.backends.cpu.get_cpu_capability() == "AVX2"
    assert hostinfo.host_class() == "avx2" and hostinfo.int8_saturates()
    # torch's oneDNN: the ISA it dispatches to, from its verbose header
    code = ("import torch; torch.mkldnn_convolution(torch.rand(1, 8, 8, 8), torch.rand(8, 8, 3, 3), None, "
            "[1, 1], [1, 1], [1, 1], 1)")
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "ONEDNN_VERBOSE": "1"},
                         capture_output=True, text=True, timeout=300, check=True).stdout
    isa = [ln for ln in out.splitlines() if ",info,cpu,isa:" in ln]
    assert isa and "AVX2" in isa[0] and not _above_avx2(isa[0].replace("AVX-512", "avx512")), isa
    # OpenVINO's CPU plugin: the kernels it compiled a convolution to
    import openvino as ov
    import openvino.opset13 as ops
    x = ops.parameter([1, 16, 16, 16], np.float32, name="x")
    w = ops.constant(np.random.default_rng(0).standard_normal((16, 16, 3, 3)).astype(np.float32))
    model = ov.Model([ops.relu(ops.convolution(x, w, [1, 1], [1, 1], [1, 1], [1, 1]))], [x], "isa-probe")
    compiled = ov.Core().compile_model(model, "CPU", {"INFERENCE_PRECISION_HINT": "f32"})
    kernels = [op.get_rt_info()["primitiveType"].astype(str) for op in compiled.get_runtime_model().get_ops()
               if "primitiveType" in op.get_rt_info()]
    assert any("avx2" in k for k in kernels) and not any(_above_avx2(k) for k in kernels), kernels
    assert "BF16" not in ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")


@pytest.mark.slow
@pytest.mark.skipif(not X86, reason="the caps name x86 ISAs (an Arm host has no AVX2 to cap at)")
def test_the_isa_sensitive_tests_pass_again_with_the_libraries_capped_at_avx2(tmp_path):
    """One pytest process, without xdist, over ``-m "isa_sensitive and not slow"`` with the caps
    in its environment; the cap check above must have run and passed in it (9 tests, about 30 s
    on the 2-vCPU AVX2 EPYC)."""
    if CAPPED:
        pytest.skip("already inside the capped re-run")
    from drift_edge import hostinfo
    if not hostinfo.isa_flags().get("avx2"):
        pytest.skip("this x86 host has no AVX2 to cap at")
    report = tmp_path / "capped.xml"
    env = {**os.environ, **CAPS, ISA_CAP_ENV: "avx2"}
    cp = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider",
                         "-m", "isa_sensitive and not slow", f"--junitxml={report}", "tests"],
                        cwd=REPO, env=env, capture_output=True, text=True, timeout=1800)
    assert cp.returncode == 0, cp.stdout[-6000:] + cp.stderr[-2000:]
    cases = {f"{c.get('classname')}::{c.get('name')}": [e.tag for e in c] for c in ET.parse(report).iter("testcase")}
    assert cases.get("tests.test_isa_cap::test_the_isa_cap_is_in_force") == [], cases   # ran and passed
    assert len(cases) >= 8 and all(not {"skipped", "failure", "error"} & set(tags) for tags in cases.values()), cases
    assert not any(k.endswith("test_the_isa_sensitive_tests_pass_again_with_the_libraries_capped_at_avx2")
                   for k in cases)
