"""Loading the models that plug into the SDXL generator: ControlNets and the IP-Adapter, with messages that say
what is missing and how to get it (`ModelLoadError`)."""

from __future__ import annotations

from typing import Any

import torch
from diffusers import ControlNetModel, DiffusionPipeline

from ...utils.hub import (
    DEFAULT_IP_ADAPTER,
    IP_ADAPTER_SUBFOLDER,
    IP_ADAPTER_WEIGHTS,
    ModelLoadError,
    hub_load_errors,
    missing_weights_message,
)

__all__ = ["load_controlnet", "load_ip_adapter"]


def load_controlnet(reference: str, dtype: torch.dtype | None = None) -> ControlNetModel:
    """An SDXL `ControlNetModel` from a hub id or local folder, on the CPU. Raises `ModelLoadError`."""
    try:
        return ControlNetModel.from_pretrained(reference, torch_dtype=dtype)
    except hub_load_errors() as err:
        raise ModelLoadError(missing_weights_message("the ControlNet", reference, "controlnet", err)) from err


def load_ip_adapter(pipeline: DiffusionPipeline | Any, reference: str = DEFAULT_IP_ADAPTER) -> None:
    """Loads the SDXL IP-Adapter (and its image encoder) into `pipeline` with diffusers' loader, unless it has one.

    Raises:
        ModelLoadError: The weights could not be loaded.
    """
    if getattr(pipeline, "image_encoder", None) is not None:
        return
    try:
        pipeline.load_ip_adapter(reference, subfolder=IP_ADAPTER_SUBFOLDER, weight_name=IP_ADAPTER_WEIGHTS)
    except hub_load_errors() as err:
        raise ModelLoadError(missing_weights_message("the IP-Adapter", reference, "ip_adapter", err)) from err
