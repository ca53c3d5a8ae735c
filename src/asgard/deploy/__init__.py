"""Deployment: the onboard pipeline (student encoder -> policy -> student monitor), its artifact, ONNX and C export."""

from asgard.deploy.c_export import CompiledOnboard, export_c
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
    "CompiledOnboard",
    "OnboardBatchController",
    "OnboardController",
    "OnboardPipeline",
    "OnboardSpec",
    "OnnxOnboard",
    "StepRecord",
    "export_c",
    "export_onnx",
    "load_onboard",
]
