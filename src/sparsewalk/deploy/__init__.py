"""Deployment: the exported ONNX graph and its metadata."""
