import os
import tempfile

import pytest
import torch

torch.set_num_threads(1)
os.environ.setdefault("OMP_NUM_THREADS", "1")
# the tests' own signing key (drift_edge.trust), never the user's ~/.config/drift-edge/export.key;
# child processes inherit it, so what a test exports loads in its bench workers
os.environ["DRIFT_EDGE_KEY_FILE"] = os.path.join(tempfile.mkdtemp(prefix="drift-edge-test-key-"), "export.key")

from drift_edge.models import list_models  # noqa: E402

#: set by tests/test_isa_cap.py for its re-run of the ``isa_sensitive`` tests with torch, oneDNN (and so
#: OpenVINO's CPU plugin) and FBGEMM capped at AVX2: drift_edge then reads the capped host too (no ISA flag
#: above AVX2), so its host-class choices (reduce_range, the fallback's weights stage) follow the kernels
#: that run. ONNX Runtime's MLAS and XNNPACK cannot be capped and still run the host's best kernels.
ISA_CAP_ENV = "DRIFT_EDGE_TEST_ISA_CAP"
if os.environ.get(ISA_CAP_ENV) == "avx2":
    from drift_edge import hostinfo  # noqa: E402
    _host_isa_flags = hostinfo.isa_flags
    hostinfo.isa_flags = lambda: {f: f == "avx2" and v for f, v in _host_isa_flags().items()}

ARCHS = list_models()


@pytest.fixture(autouse=True)
def _in_a_scratch_folder(tmp_path, monkeypatch):
    """Every test runs in its own empty folder, so a command's default outputs (``reports/``,
    ``exports/``, ``checkpoints/``) land there and never in the checkout: there a user's own
    ``drift-edge run`` may have written ``reports/latest-bench.json`` (the README's first command),
    which the output ledger rightly refuses to let a test's command replace."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(params=ARCHS)
def arch(request):
    return request.param


@pytest.fixture(scope="session")
def tiny_exports(tmp_path_factory):
    """Random-init tiny exports (fp32 + int8-static) of the four architectures, built once per
    test session through the real exporter; read-only for tests (copy before changing). ONNX
    Runtime int8 with uint8 activations, the x86 choice, so no test depends on the timing that
    ``auto`` runs (tests/test_quantize_ort.py tests ``auto`` itself)."""
    from drift_edge.export import export_arch
    root = tmp_path_factory.mktemp("tiny-exports")
    for a in ARCHS:
        export_arch(a, "tiny", root, random_init=True, quantize="static", progress=False, ort_activation="uint8")
    return root


@pytest.fixture(scope="session")
def trained_raw_only_checkpoint(tmp_path_factory):
    """A trained tiny raw-only checkpoint (one epoch on 96 samples), made once per test process
    for the tests that need real weights to export (resume, signature binding)."""
    from drift_edge.train import TrainData, recipe_for, train_model
    ck = tmp_path_factory.mktemp("trained-ck") / "tiny" / "raw-only.safetensors"
    train_model("raw-only", "tiny", recipe=recipe_for("raw-only", "tiny", epochs=1),
                data=TrainData(n_samples=96, n_test=48), out=ck, progress=False)
    return ck
