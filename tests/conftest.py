import os

import pytest
import torch

torch.set_num_threads(1)
os.environ.setdefault("OMP_NUM_THREADS", "1")

from drift_edge.models import list_models  # noqa: E402

ARCHS = list_models()


@pytest.fixture(params=ARCHS)
def arch(request):
    return request.param
