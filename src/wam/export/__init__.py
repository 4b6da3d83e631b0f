"""Exports (``wam export``): trained runs as ONNX graphs or TensorRT engines, stores as HDF5 or
Hugging Face datasets.

This layer sits above :mod:`wam.plan` (it exports the planner's proposal model too) and below
:mod:`wam.cli`. The exported world model runs in the planner through
:class:`wam.train.onnx_predictor.OnnxWorldModel`.
"""

from wam.export import stores as _stores  # noqa: F401  (registers the store formats)
from wam.export.runs import (
    ATOL,
    DENOISER_ONNX,
    MANIFEST,
    OPSET,
    RTOL,
    WORLD_MODEL_ONNX,
    ExportCheckError,
    TensorRTForward,
    export,
    exporters,
    path_kind,
    register_exporter,
    tensorrt_missing,
)

__all__ = [
    "ATOL",
    "DENOISER_ONNX",
    "MANIFEST",
    "OPSET",
    "RTOL",
    "WORLD_MODEL_ONNX",
    "ExportCheckError",
    "TensorRTForward",
    "export",
    "exporters",
    "path_kind",
    "register_exporter",
    "tensorrt_missing",
]
