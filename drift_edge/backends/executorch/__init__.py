"""ExecuTorch ``.pte`` with the XNNPACK delegate: the Arm deploy path (docs/executorch.md).

- ``export``: ``torch.export`` -> ``to_edge_transform_and_lower(partitioner=[XnnpackPartitioner()])``
  -> ``to_executorch()``, the drift-edge metadata embedded as a constant method, written atomically;
- ``quantize``: ONE int8-static build from explicit settings (PT2E, ``XNNPACKQuantizer``
  per-channel symmetric); the fallback ladder is ``drift_edge.backends.executorch.int8``'s;
- ``session``: the one way to run a ``.pte`` (``executorch.runtime``), XNNPACK's threadpool sized;
- ``census``: what XNNPACK took and what stayed on portable kernels, by multiply-adds;
- ``availability``: whether this host can build and run one (a skip record where not).

ExecuTorch is an optional extra (``pip install 'drift-edge[executorch]'``): nothing here is
imported unless a ``.pte`` is exported or opened.
"""
