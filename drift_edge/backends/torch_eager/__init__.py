"""Eager PyTorch fp32 from the checkpoint: the reference, as a ``session``."""
