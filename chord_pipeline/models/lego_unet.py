"""The LEGO-conditioned UNet of Chord (paper section 4.2.1, eq. 2).

One Stable Diffusion 2.x `UNet2DConditionModel` body is shared by every chain step. Around it, LEGO blocks:

- one input convolution per *input kind* (`render`, `approxIrr`, `approxRM`, and `noise` for diffusion
  pre-training), whose outputs are averaged (eq. 2: "the features are averaged to maintain consistent magnitude");
- per *target* (`basecolor`, `normal`, `rou_met`): its own first down block, last up block and output convolution.

The default input kinds and targets are Chord's (`chord_pipeline.maps`).

The body's own `conv_in`/`conv_out` are unused (identity) and its first down / last up block slots are never run:
the target's blocks are called in their place, so selecting a target copies no weights and mutates nothing.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from diffusers import UNet2DConditionModel
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin
from diffusers.utils import BaseOutput
from torch import nn

from ..maps import INPUT_KINDS, TARGETS
from .configs import PROMPT_LENGTH

__all__ = ["INPUT_KINDS", "TARGETS", "LegoUNet2DConditionModel", "LegoUNetOutput"]

# Features of the SD 2.x body this module runs; anything else in the UNet config would be silently ignored.
_UNSUPPORTED_UNET_OPTIONS = (
    "class_embed_type",
    "num_class_embeds",
    "addition_embed_type",
    "encoder_hid_dim",
    "time_cond_proj_dim",
)


@dataclass
class LegoUNetOutput(BaseOutput):
    """
    Args:
        sample (`torch.Tensor` of shape `[B, out_channels, h, w]`):
            The target's prediction (for Chord's single-step phase, the v-prediction at t = T).
    """

    sample: torch.Tensor


class LegoUNet2DConditionModel(ModelMixin, ConfigMixin):
    r"""
    A UNet with per-input and per-target LEGO blocks around a shared `UNet2DConditionModel` body.

    Args:
        unet_config (`dict`): Config of the shared `UNet2DConditionModel` (Stable Diffusion 2.1-base for Chord v1).
        input_kinds (`tuple[str]`): Names of the conditioning inputs, one input convolution each.
        targets (`tuple[str]`): Names of the predicted targets, one first down block, last up block and output
            convolution each.
        prompt_length (`int`): Tokens per stored prompt embedding.
    """

    _supports_gradient_checkpointing = True

    @register_to_config
    def __init__(
        self,
        unet_config: dict,
        input_kinds: Sequence[str] = INPUT_KINDS,
        targets: Sequence[str] = TARGETS,
        prompt_length: int = PROMPT_LENGTH,
    ):
        super().__init__()
        for option in _UNSUPPORTED_UNET_OPTIONS:
            if unet_config.get(option) is not None:
                raise ValueError(f"`unet_config` sets `{option}`, which the LEGO UNet does not support (SD 2.x body).")
        if not input_kinds or not targets:
            raise ValueError("`input_kinds` and `targets` must each name at least one entry.")
        body = UNet2DConditionModel.from_config(unet_config)
        channels = body.config.block_out_channels[0]
        in_channels, out_channels = body.config.in_channels, body.config.out_channels
        self.conv_ins = nn.ModuleDict({kind: nn.Conv2d(in_channels, channels, 3, padding=1) for kind in input_kinds})
        self.conv_outs = nn.ModuleDict({name: nn.Conv2d(channels, out_channels, 3, padding=1) for name in targets})
        self.first_down_blocks = nn.ModuleDict({name: copy.deepcopy(body.down_blocks[0]) for name in targets})
        self.last_up_blocks = nn.ModuleDict({name: copy.deepcopy(body.up_blocks[-1]) for name in targets})
        # The body keeps its structure (so its config stays true) but without the parts the LEGO blocks replace.
        body.conv_in, body.conv_out = nn.Identity(), nn.Identity()
        body.down_blocks[0], body.up_blocks[-1] = nn.Identity(), nn.Identity()
        self.unet = body
        # Constant per target (the prompt "Basecolor", "Normal", "Roughness and Metallic" through the text
        # encoder), computed once when a checkpoint is converted, so inference needs no text encoder.
        self.register_buffer(
            "prompt_embeds", torch.zeros(len(targets), prompt_length, body.config.cross_attention_dim)
        )

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(self.config.targets)

    @property
    def input_kinds(self) -> tuple[str, ...]:
        return tuple(self.config.input_kinds)

    @property
    def num_upsamplers(self) -> int:
        return len(self.unet.config.block_out_channels) - 1

    def prompt_embedding(self, target: str, batch_size: int = 1) -> torch.Tensor:
        """The stored prompt embedding of `target`, `[batch_size, prompt_length, cross_attention_dim]`."""
        self._check_target(target)
        return self.prompt_embeds[self.targets.index(target)][None].expand(batch_size, -1, -1)

    def set_prompt_embeddings(self, embeddings: Mapping[str, torch.Tensor]) -> None:
        """Stores one `[prompt_length, dim]` (or `[1, prompt_length, dim]`) embedding per target."""
        missing = set(self.targets) - set(embeddings)
        if missing:
            raise ValueError(f"`embeddings` lacks the targets {sorted(missing)}.")
        stacked = torch.stack([embeddings[name].reshape(self.prompt_embeds.shape[1:]) for name in self.targets])
        self.prompt_embeds = stacked.to(self.prompt_embeds)

    def _check_target(self, target: str) -> None:
        if target not in self.targets:
            raise ValueError(f"`target` must be one of {self.targets}, got {target!r}.")

    def forward(
        self,
        target: str,
        conditions: Mapping[str, torch.Tensor],
        timestep: torch.Tensor | float | int,
        encoder_hidden_states: torch.Tensor | None = None,
        return_dict: bool = True,
    ) -> LegoUNetOutput | tuple[torch.Tensor]:
        r"""
        Runs one target's prediction.

        Args:
            target (`str`): Which target to predict (selects its first down block, last up block, output conv).
            conditions (`Mapping[str, torch.Tensor]`): Latents per input kind, each `[B, in_channels, h, w]`; their
                input convolutions' outputs are averaged (paper eq. 2).
            timestep (`torch.Tensor` or `float` or `int`): The diffusion timestep (999 for the single-step phase).
            encoder_hidden_states (`torch.Tensor`, *optional*): `[B, tokens, dim]`; the target's stored prompt
                embedding by default.
            return_dict (`bool`, defaults to `True`): Return a `LegoUNetOutput` instead of a tuple.
        """
        self._check_target(target)
        if not conditions:
            raise ValueError("`conditions` must hold at least one latent.")
        unknown = set(conditions) - set(self.input_kinds)
        if unknown:
            raise ValueError(f"`conditions` has unknown input kinds {sorted(unknown)}; known: {self.input_kinds}.")
        latents = list(conditions.values())
        batch = latents[0].shape[0]
        # Paper eq. 2: the mean of the per-input features.
        sample = sum(self.conv_ins[kind](latent) for kind, latent in conditions.items()) / len(conditions)  # [B,C,h,w]
        if encoder_hidden_states is None:
            encoder_hidden_states = self.prompt_embedding(target, batch).to(sample.dtype)

        body = self.unet
        time_embedding = body.time_embedding(body.get_time_embed(sample=sample, timestep=timestep), None)  # [B,T]
        # Like the stock UNet: pass explicit upsample sizes when the latent is not a multiple of the total stride.
        factor = 2**self.num_upsamplers
        forward_upsample_size = any(size % factor for size in sample.shape[-2:])

        down_blocks = [self.first_down_blocks[target], *body.down_blocks[1:]]
        up_blocks = [*body.up_blocks[:-1], self.last_up_blocks[target]]
        residuals: tuple[torch.Tensor, ...] = (sample,)
        for block in down_blocks:
            if getattr(block, "has_cross_attention", False):
                sample, block_residuals = block(
                    hidden_states=sample, temb=time_embedding, encoder_hidden_states=encoder_hidden_states
                )
            else:
                sample, block_residuals = block(hidden_states=sample, temb=time_embedding)
            residuals += block_residuals
        sample = body.mid_block(sample, time_embedding, encoder_hidden_states=encoder_hidden_states)
        for index, block in enumerate(up_blocks):
            skip = residuals[-len(block.resnets) :]
            residuals = residuals[: -len(block.resnets)]
            is_last = index == len(up_blocks) - 1
            upsample_size = residuals[-1].shape[2:] if forward_upsample_size and not is_last else None
            if getattr(block, "has_cross_attention", False):
                sample = block(
                    hidden_states=sample,
                    temb=time_embedding,
                    res_hidden_states_tuple=skip,
                    encoder_hidden_states=encoder_hidden_states,
                    upsample_size=upsample_size,
                )
            else:
                sample = block(
                    hidden_states=sample,
                    temb=time_embedding,
                    res_hidden_states_tuple=skip,
                    upsample_size=upsample_size,
                )
        sample = body.conv_act(body.conv_norm_out(sample))
        sample = self.conv_outs[target](sample)  # [B,out_channels,h,w]
        if not return_dict:
            return (sample,)
        return LegoUNetOutput(sample=sample)
