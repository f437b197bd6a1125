"""Loading the official Chord v1 checkpoint (`chord_v1.safetensors`) into this package's modules.

`chord_pipeline.models.official_checkpoint` knows the layout (and stays free of diffusers and transformers, so the
CLI's error handling imports it cheaply); this module builds the modules and fills them.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping

import torch
from accelerate import init_empty_weights
from diffusers import AutoencoderKL
from safetensors.torch import load_file
from transformers import CLIPTextConfig, CLIPTextModel

from .lego_unet import LegoUNet2DConditionModel
from .official_checkpoint import check_keys, match_text_encoder_keys, split_official_state_dict

__all__ = ["build_official_modules", "load_official_checkpoint", "read_official_checkpoint"]


class PhaseClock:
    """Adds the seconds since the previous mark to `timings[phase]` at each mark (nothing when `timings` is None)."""

    def __init__(self, timings: dict[str, float] | None):
        self.timings = timings
        self.last = time.perf_counter()

    def mark(self, phase: str) -> None:
        now = time.perf_counter()
        if self.timings is not None:
            self.timings[phase] = self.timings.get(phase, 0.0) + now - self.last
        self.last = now


def read_official_checkpoint(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file. Raises `ValueError` naming `checkpoint` if it is not readable."""
    try:
        return load_file(str(path))
    except Exception as error:  # safetensors raises its own error types for corrupt headers
        raise ValueError(f"`checkpoint` {str(path)!r} is not a readable safetensors file: {error}") from error


def build_official_modules(
    unet_config: dict, vae_config: dict, text_config: dict
) -> tuple[LegoUNet2DConditionModel, AutoencoderKL, CLIPTextModel]:
    """The LEGO UNet, VAE and CLIP text encoder of these configs on the meta device: no memory, no initialisation."""
    with init_empty_weights():
        unet = LegoUNet2DConditionModel(unet_config)
        vae = AutoencoderKL.from_config(vae_config)
        text_encoder = CLIPTextModel(CLIPTextConfig(**text_config))
    return unet, vae, text_encoder


def load_official_checkpoint(
    path: str | os.PathLike,
    unet_config: dict,
    vae_config: dict,
    text_config: dict,
    torch_dtype: torch.dtype,
    prompt_embeddings: Callable[[CLIPTextModel], Mapping[str, torch.Tensor]],
    timings: dict[str, float] | None = None,
) -> tuple[LegoUNet2DConditionModel, AutoencoderKL]:
    """The UNet (with its prompt embeddings) and VAE of an official-layout checkpoint, in eval mode.

    Args:
        path: The local `.safetensors` file.
        unet_config, vae_config, text_config: The architectures (`chord_pipeline.models.configs` for Chord v1).
        torch_dtype: Dtype of the UNet's and VAE's weights.
        prompt_embeddings: The float32 text encoder (the file's weights) -> `{target: [77, dim] embedding}`.
        timings: If given, the seconds of each phase (`read`, `split`, `build`, `check`, `text`, `assign`) are
            added to it.

    Raises:
        ValueError: if the file is not a safetensors file; `ChordCheckpointError` if it is not in the official
            layout of these configs.
    """
    clock = PhaseClock(timings)
    state_dict = read_official_checkpoint(path)
    clock.mark("read")
    lego_state, vae_state, text_state, _ = split_official_state_dict(
        state_dict, num_up_blocks=len(unet_config["up_block_types"])
    )
    del state_dict
    clock.mark("split")
    unet, vae, text_encoder = build_official_modules(unet_config, vae_config, text_config)
    clock.mark("build")
    text_state = match_text_encoder_keys(text_state, set(text_encoder.state_dict()))
    check_keys("text encoder", text_state, text_encoder)
    check_keys("VAE", vae_state, vae)
    check_keys("UNet", {**lego_state, "prompt_embeds": unet.prompt_embeds}, unet)
    clock.mark("check")
    text_encoder.load_state_dict({k: v.float() for k, v in text_state.items()}, strict=True, assign=True)
    embeddings = prompt_embeddings(text_encoder.eval())
    del text_encoder, text_state
    clock.mark("text")
    lego_state["prompt_embeds"] = torch.stack([embeddings[name] for name in unet.targets])
    unet.load_state_dict({k: v.to(torch_dtype) for k, v in lego_state.items()}, strict=True, assign=True)
    vae.load_state_dict({k: v.to(torch_dtype) for k, v in vae_state.items()}, strict=True, assign=True)
    clock.mark("assign")
    return unet.eval(), vae.eval()
