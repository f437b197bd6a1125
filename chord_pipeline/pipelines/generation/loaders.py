"""Loading the models that plug into the SDXL generator: ControlNets and the IP-Adapter, with messages that say
what is missing and how to get it (`ModelLoadError`).

Each loader first decides whether its model is local or downloadable (`chord_pipeline.utils.hub.hub_load_kwargs`:
the local cache, then one bounded hub probe), so a model that is neither fails in about a second at most instead of
sitting in the hub's retries, and a cached one loads from the cache when the hub does not answer."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch

from ...utils.hub import (
    DEFAULT_IP_ADAPTER,
    IP_ADAPTER_FILE,
    IP_ADAPTER_SUBFOLDER,
    IP_ADAPTER_WEIGHTS,
    ModelLoadError,
    hub_load_errors,
    hub_load_kwargs,
    missing_weights_message,
)

if TYPE_CHECKING:
    from diffusers import ControlNetModel, DiffusionPipeline

__all__ = ["load_controlnet", "load_ip_adapter"]


def load_controlnet(reference: str, dtype: torch.dtype | None = None) -> ControlNetModel:
    """An SDXL `ControlNetModel` from a hub id or local folder, on the CPU. Raises `ModelLoadError`."""
    how = hub_load_kwargs("the ControlNet", reference, "config.json", "controlnet")
    # Imported here: diffusers takes seconds, and `chord_pipeline.loading` imports this module for any estimate.
    from diffusers import ControlNetModel

    try:
        return ControlNetModel.from_pretrained(reference, torch_dtype=dtype, **how)
    except hub_load_errors() as err:
        raise ModelLoadError(missing_weights_message("the ControlNet", reference, "controlnet", err)) from err


def load_ip_adapter(pipeline: DiffusionPipeline | Any, reference: str = DEFAULT_IP_ADAPTER) -> None:
    """Loads the SDXL IP-Adapter (and its image encoder) into `pipeline` with diffusers' loader, unless it has one.

    Raises:
        ModelLoadError: The weights could not be loaded.
    """
    if getattr(pipeline, "image_encoder", None) is not None:
        return
    how = hub_load_kwargs("the IP-Adapter", reference, IP_ADAPTER_FILE, "ip_adapter")
    try:
        pipeline.load_ip_adapter(reference, subfolder=IP_ADAPTER_SUBFOLDER, weight_name=IP_ADAPTER_WEIGHTS, **how)
    except hub_load_errors() as err:
        raise ModelLoadError(missing_weights_message("the IP-Adapter", reference, "ip_adapter", err)) from err
