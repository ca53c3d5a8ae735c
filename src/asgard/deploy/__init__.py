"""Deployment: the onboard pipeline (student encoder -> policy -> student monitor), its artifact, ONNX export."""

from asgard.deploy.export import ONNX_INPUTS, ONNX_OUTPUTS, OnnxOnboard, export_onnx
from asgard.deploy.onboard import (
    ONBOARD_KIND,
    OnboardBatchController,
    OnboardController,
    OnboardPipeline,
    OnboardSpec,
    StepRecord,
    load_onboard,
)

__all__ = [
    "ONBOARD_KIND",
    "ONNX_INPUTS",
    "ONNX_OUTPUTS",
    "OnboardBatchController",
    "OnboardController",
    "OnboardPipeline",
    "OnboardSpec",
    "OnnxOnboard",
    "StepRecord",
    "export_onnx",
    "load_onboard",
]
