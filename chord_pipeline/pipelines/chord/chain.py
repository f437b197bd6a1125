"""The chain of rendering decomposition: single-step predictions, each decoded and fed to the next.

What inference (`ChordPipeline`) and training (`chord_pipeline.training.chain`) share: the VAE's encode and decode,
one single-step prediction of the LEGO UNet at t = T, the chain's intermediate inputs (the approximate irradiance and
the roughness/metalness grid search) and the chain itself (paper section 4.2.2; reference sections 2-3).
"""

from collections.abc import Callable

import torch
from diffusers import AutoencoderKL, DDIMScheduler

from ...maps import CHAIN_STEPS, pack_rou_met
from ...models.lego_unet import LegoUNet2DConditionModel
from ...physics.grid_search import search_roughness_metalness
from ...physics.irradiance import approximate_irradiance
from ...physics.lighting import estimate_light_direction

__all__ = ["chain_input", "decode_latent", "encode_image", "run_chord_chain", "single_step_latent"]


def encode_image(vae: AutoencoderKL, image: torch.Tensor) -> torch.Tensor:
    """`[B, 1 or 3, H, W]` in [0, 1] (on the VAE's device) -> scaled latent `[B, 4, H/f, W/f]`: the posterior mean,
    no sampling (reference section 2). A 1-channel image is repeated to 3 channels first."""
    if image.shape[1] == 1:
        image = image.expand(-1, 3, -1, -1)
    image = (image * 2.0 - 1.0).to(dtype=vae.dtype)
    return vae.encode(image).latent_dist.mean * vae.config.scaling_factor


def decode_latent(vae: AutoencoderKL, latent: torch.Tensor) -> torch.Tensor:
    """Scaled latent -> image `[B, 3, H, W]` float32 in [0, 1] (reference section 2)."""
    image = vae.decode(latent.to(vae.dtype) / vae.config.scaling_factor).sample
    return (image.float() / 2.0 + 0.5).clamp(0.0, 1.0)


def single_step_latent(
    unet: LegoUNet2DConditionModel, scheduler: DDIMScheduler, target: str, conditions: dict[str, torch.Tensor]
) -> torch.Tensor:
    """The clean latent of one single-step prediction at t = T (reference section 3, steps 1-5), float32 `[B,4,h,w]`.

    DDIM's clean-sample estimate for v-prediction applied to an all-zero sample at t = T:
    `z0 = sqrt(a_T) * 0 - sqrt(1 - a_T) * v`, and `a_T = 0` with a zero-terminal-SNR schedule, so `z0 = -v`.
    """
    timestep = scheduler.config.num_train_timesteps - 1
    conditions = {kind: latent.to(unet.dtype) for kind, latent in conditions.items()}
    velocity = unet(target, conditions, timestep).sample  # [B,4,h,w]
    alpha_bar = scheduler.alphas_cumprod[timestep].to(velocity.device, torch.float32)
    return -torch.sqrt(1.0 - alpha_bar) * velocity.float()


def run_chord_chain(
    image: torch.Tensor,
    encode: Callable[[torch.Tensor], torch.Tensor],
    predict: Callable[[str, dict[str, torch.Tensor]], torch.Tensor],
    light_direction: torch.Tensor | None = None,
    grid_search_view: str = "perspective",
    on_step: Callable[[str, dict[str, torch.Tensor]], None] | None = None,
) -> dict[str, torch.Tensor]:
    """The chain of rendering decomposition (paper section 4.2.2, reference section 3), one function for inference
    and training: each step's decoded prediction feeds the next.

    The steps and their inputs are `chord_pipeline.maps.CHAIN_STEPS`: each step predicts its target from the latents
    of the input kinds it declares. An intermediate input (`approxIrr`, `approxRM`) is computed from the predictions
    so far when a step first needs it (`chain_input`), and every input image is encoded once.

    Args:
        image: `[B, 3, H, W]` float32 in [0, 1], on the networks' device.
        encode: Image `[B, C, H, W]` -> latent (`encode_image`); the image's latent is computed once and reused.
        predict: `(target, {input kind: latent})` -> decoded prediction `[B, 3, H, W]` in [0, 1].
        light_direction: `[B, 3]` light for the grid search; estimated from the approximate irradiance if None.
        grid_search_view: Camera of the roughness/metalness search.
        on_step: Called after each of the three predictions with its target and the chain so far (the decoded
            maps and intermediates by name), which it may update (progress bars, `callback_on_step_end`).

    Returns:
        The raw decoded maps and intermediates: `basecolor`, `approxIrr`, `light_direction`, `normal` (before
        renormalisation), `approxRM`, `rou_met`.
    """
    chain: dict[str, torch.Tensor] = {"render": image}
    latents = {"render": encode(image)}  # [B,4,h,w], reused by every step
    for target, kinds in CHAIN_STEPS:
        for kind in kinds:
            if kind not in latents:
                chain.update(chain_input(kind, chain, light_direction, grid_search_view))
                latents[kind] = encode(chain[kind])  # [B,4,h,w]
        chain[target] = predict(target, {kind: latents[kind] for kind in kinds})  # [B,3,H,W]
        if on_step is not None:
            on_step(target, chain)
    del chain["render"]
    return chain


def chain_input(
    kind: str, chain: dict[str, torch.Tensor], light_direction: torch.Tensor | None, grid_search_view: str
) -> dict[str, torch.Tensor]:
    """The image of an intermediate input kind, from the texture (`chain["render"]`) and the chain's predictions so
    far; returns it under `kind`, with the light direction alongside `approxIrr`.

    - `approxIrr` (after the basecolor): the approximate irradiance (paper eq. 3), and the light estimated from it
      (reference section 5) unless `light_direction` is given.
    - `approxRM` (after the normal): the roughness/metalness grid search under that light (paper eqs. 4-6), packed
      like the `rou_met` target.
    """
    image = chain["render"]
    if kind == "approxIrr":
        irradiance = approximate_irradiance(image, chain["basecolor"])  # [B,3,H,W]
        if light_direction is None:
            # The light search and the grid search are arg-maxima: no gradient flows through them (in training).
            light_direction = estimate_light_direction(irradiance.detach())  # [B,3]
        light_direction = light_direction.to(device=image.device, dtype=torch.float32)
        return {"approxIrr": irradiance, "light_direction": light_direction}
    if kind == "approxRM":
        basecolor, normal = chain["basecolor"].detach(), chain["normal"].detach()
        rm = search_roughness_metalness(
            image, basecolor, normal, chain["light_direction"], view=grid_search_view
        )  # [B,2,H,W]
        return {"approxRM": pack_rou_met(rm[:, 0:1], rm[:, 1:2])}  # [B,3,H,W]
    raise ValueError(f"`kind` must be an intermediate input of the chain ('approxIrr' or 'approxRM'), got {kind!r}.")
