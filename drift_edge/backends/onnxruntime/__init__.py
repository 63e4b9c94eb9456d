"""ONNX Runtime: ``session`` (the deploy session, its options, file sessions for export and int8)."""
