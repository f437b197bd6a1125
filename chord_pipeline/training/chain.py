"""The networks of one training step, as one `nn.Module` per phase (paper section 4.2).

Each module holds the trainable LEGO UNet and the frozen VAE and runs every network call of a training step in one
`forward`, so that `accelerate` (DistributedDataParallel) synchronises the gradients once per step.

- `SingleStepChain`: the single-step phase. The chain runs exactly as at inference (`run_chord_chain`, the function
  `ChordPipeline` runs): basecolor, then the approximate irradiance and the estimated light, the normal, the
  roughness/metalness grid search, then roughness and metalness, each prediction decoded to image space by the
  VAE (t = T, no noise input).
- `DiffusionPretraining`: the optional pre-training phase, v-prediction diffusion training of every chain step with
  the `noise` input convolution (paper eq. 2 with the noisy target latent). There is no prediction to feed forward
  at a random timestep, so each step is conditioned on the intermediate images computed from the ground truth by
  the same chain functions (irradiance from the true basecolor, grid search with the true basecolor and normal).
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from diffusers import AutoencoderKL, DDIMScheduler
from torch import nn

from ..maps import CHAIN_STEPS, NOISE_INPUT, pack_rou_met, split_rou_met
from ..models.lego_unet import LegoUNet2DConditionModel
from ..physics.grid_search import search_roughness_metalness
from ..physics.irradiance import approximate_irradiance
from ..physics.lighting import estimate_light_direction
from ..physics.normals import renormalize_normal
from ..pipelines.chord.chain import decode_latent, encode_image, run_chord_chain, single_step_latent

__all__ = ["NOISE_INPUT", "DiffusionPretraining", "SingleStepChain", "chain_maps", "target_images"]


def chain_maps(raw: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The chain's raw decoded outputs -> the predicted maps, post-processed as at inference (reference section 8):
    `basecolor`, `normal` (renormalised), `roughness` and `metalness` (split from the last step, `split_rou_met`)."""
    roughness, metalness = split_rou_met(raw["rou_met"])
    return {
        "basecolor": raw["basecolor"],
        "normal": renormalize_normal(raw["normal"]),
        "roughness": roughness,
        "metalness": metalness,
    }


def target_images(maps: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Ground-truth maps -> the image each chain target decodes to: `basecolor`, `normal`, and `rou_met`
    (`pack_rou_met`; reference sections 3 and 8), each `[B, 3, H, W]`."""
    return {
        "basecolor": maps["basecolor"],
        "normal": maps["normal"],
        "rou_met": pack_rou_met(maps["roughness"], maps["metalness"]),
    }


class _ChainModule(nn.Module):
    def __init__(self, unet: LegoUNet2DConditionModel, vae: AutoencoderKL, scheduler: DDIMScheduler) -> None:
        super().__init__()
        if not isinstance(unet, LegoUNet2DConditionModel):
            raise ValueError(f"`unet` must be a LegoUNet2DConditionModel, got {type(unet).__name__}.")
        if not isinstance(vae, AutoencoderKL):
            raise ValueError(f"`vae` must be an AutoencoderKL, got {type(vae).__name__}.")
        self.unet = unet
        self.vae = vae.requires_grad_(False)
        self.scheduler = scheduler

    def train(self, mode: bool = True) -> _ChainModule:
        super().train(mode)
        self.vae.eval()  # frozen: no dropout or statistics updates whatever the mode
        return self


class SingleStepChain(_ChainModule):
    r"""The single-step phase's networks: the whole chain on a batch, differentiable with respect to the UNet.

    Args:
        unet (`LegoUNet2DConditionModel`): The trained UNet.
        vae (`AutoencoderKL`): Frozen; gradients flow through its decoder into the UNet.
        scheduler (`DDIMScheduler`): The zero-terminal-SNR v-prediction schedule (only t = T is used).
        grid_search_view (`str`, defaults to `"perspective"`): Camera of the roughness/metalness search, as the
            pipeline's `grid_search_view`.
        chain_gradients (`bool`, defaults to `False`): Let the normal step's losses flow back into the basecolor
            step through the VAE encoder of the approximate irradiance (the light search and the grid search are
            arg-maxima and pass no gradient, so the last step never reaches earlier ones). Off by default: each
            step is trained by its own maps' losses (the render terms reach every step through its own predicted
            map), and the encoder's activations are not kept.
    """

    def __init__(
        self,
        unet: LegoUNet2DConditionModel,
        vae: AutoencoderKL,
        scheduler: DDIMScheduler,
        grid_search_view: str = "perspective",
        chain_gradients: bool = False,
    ) -> None:
        super().__init__(unet, vae, scheduler)
        self.grid_search_view = grid_search_view
        self.chain_gradients = chain_gradients

    def _encode(self, image: torch.Tensor) -> torch.Tensor:
        if self.chain_gradients:
            return encode_image(self.vae, image)
        with torch.no_grad():
            return encode_image(self.vae, image)

    def _predict(self, target: str, conditions: dict[str, torch.Tensor]) -> torch.Tensor:
        return decode_latent(self.vae, single_step_latent(self.unet, self.scheduler, target, conditions))

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """`[B, 3, H, W]` sRGB in [0, 1] -> the chain's raw outputs (see `run_chord_chain`), the light estimated from
        the predicted basecolor as at inference."""
        return run_chord_chain(image.float(), self._encode, self._predict, None, self.grid_search_view)


class DiffusionPretraining(_ChainModule):
    r"""The pre-training phase's networks: v-predictions of every chain step at random timesteps.

    Args:
        unet (`LegoUNet2DConditionModel`): The trained UNet; it needs the `noise` input kind.
        vae (`AutoencoderKL`): Frozen.
        scheduler (`DDIMScheduler`): The noise schedule (`add_noise`, `get_velocity`).
        grid_search_view (`str`, defaults to `"perspective"`): Camera of the grid search of the `approxRM` input.
    """

    def __init__(
        self,
        unet: LegoUNet2DConditionModel,
        vae: AutoencoderKL,
        scheduler: DDIMScheduler,
        grid_search_view: str = "perspective",
    ) -> None:
        super().__init__(unet, vae, scheduler)
        if NOISE_INPUT not in unet.input_kinds:
            raise ValueError(f"`unet` has no `{NOISE_INPUT}` input kind, which diffusion pre-training needs.")
        self.grid_search_view = grid_search_view

    @torch.no_grad()
    def conditions(self, image: torch.Tensor, maps: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The conditioning latents of every input kind, from the image and the ground-truth maps."""
        irradiance = approximate_irradiance(image, maps["basecolor"])  # [B,3,H,W]
        light = estimate_light_direction(irradiance)  # [B,3]
        rm = search_roughness_metalness(image, maps["basecolor"], maps["normal"], light, view=self.grid_search_view)
        approx_rm = pack_rou_met(rm[:, 0:1], rm[:, 1:2])  # [B,3,H,W]
        return {
            "render": encode_image(self.vae, image),
            "approxIrr": encode_image(self.vae, irradiance),
            "approxRM": encode_image(self.vae, approx_rm),
        }

    def forward(
        self,
        image: torch.Tensor,
        maps: Mapping[str, torch.Tensor],
        noise: Mapping[str, torch.Tensor],
        timesteps: Mapping[str, torch.Tensor],
    ) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        """Eq. 2 with the noisy target: `v_hat = v((sum_i phi_i(c_i) + phi_z(z_t)) / (k + 1), tau(D_z), t)`.

        Args:
            image: `[B, 3, H, W]` sRGB in [0, 1].
            maps: Ground truth (`basecolor`, `normal`, `roughness`, `metalness`).
            noise: Per target, `[B, 4, h, w]` standard normal noise.
            timesteps: Per target, `[B]` integer timesteps in [0, T).

        Returns:
            Per target, `(v_hat, v)`: the predicted and the true velocity, `[B, 4, h, w]`.
        """
        image = image.float()
        conditions = self.conditions(image, maps)
        targets = target_images(maps)
        outputs = {}
        for target, kinds in CHAIN_STEPS:
            with torch.no_grad():
                clean = encode_image(self.vae, targets[target]).float()  # [B,4,h,w]
            eps, t = noise[target].to(clean), timesteps[target].to(clean.device)
            noisy = self.scheduler.add_noise(clean, eps, t)
            velocity = self.scheduler.get_velocity(clean, eps, t)
            step_conditions = {kind: conditions[kind].to(self.unet.dtype) for kind in kinds}
            step_conditions[NOISE_INPUT] = noisy.to(self.unet.dtype)
            predicted = self.unet(target, step_conditions, t).sample
            outputs[target] = (predicted, velocity)
        return outputs
