"""TorchScript: ``session`` (a traced archive, loaded with its embedded metadata)."""
