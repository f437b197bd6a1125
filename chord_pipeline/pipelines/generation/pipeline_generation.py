"""Text (or image) to PBR material: a tileable texture from the stock diffusers SDXL pipelines, then Chord.

`ChordMaterialGenerator` composes, without forking any of them, diffusers' `StableDiffusionXLPipeline` (text to
image), `StableDiffusionXLImg2ImgPipeline` (variations of a reference image), `StableDiffusionXLInpaintPipeline`
(repainting a masked region) and optionally `StableDiffusionXLControlNetPipeline`. The three derived pipelines are
made lazily with `from_pipe`, so they share the base pipeline's weights (one copy in memory). Every generation runs
inside `seamless_scope`, which pads the UNet's, VAE's and ControlNet's convolutions circularly for that call on its
thread only: the texture tiles, and the modules are not switched.

Each request is self-contained: it gets what it asked for whatever ran before. What the shared pipelines keep
between calls (the IP-Adapter's scale on the UNet's attention processors, the image encoder registered on a derived
pipeline) is set by every call under the generator's lock, and a request without a reference image on a generator
that has an IP-Adapter runs it at scale 0 (diffusers then skips its attention: the texture is that of a generator
that never had one). The ControlNet is an argument of the call, never swapped on the shared generator.

The texture then goes through an estimator with `ChordPipeline`'s call shape (`ChordPipeline` with the real weights,
or the weightless `ClassicChordEstimator`), which returns the `Material`.
"""

from __future__ import annotations

import random
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import PIL.Image
import torch
from diffusers import (
    DiffusionPipeline,
    StableDiffusionXLControlNetPipeline,
    StableDiffusionXLImg2ImgPipeline,
    StableDiffusionXLInpaintPipeline,
    StableDiffusionXLPipeline,
)

from ...materials import Material
from ...models.seamless import seamless_scope
from ...utils.hub import DEFAULT_IP_ADAPTER
from ...utils.image_ops import resize_periodic, to_image_tensor, to_mask_tensor, to_pil
from ...utils.validation import check_bool, check_int, check_number
from .editing import edit_material
from .loaders import load_controlnet, load_ip_adapter
from .outputs import GeneratedTexture, GenerationOutput
from .prompts import DEFAULT_NEGATIVE_PROMPT, TEXTURE_PROMPT_TEMPLATE, build_prompt

__all__ = ["GENERATION_MODES", "ChordMaterialGenerator", "GeneratedTexture", "GenerationOutput"]

GENERATION_MODES: tuple[str, ...] = ("text", "img2img", "inpaint", "controlnet")
OUTPUT_TYPES: tuple[str, ...] = ("pil", "pt", "np")
# Height and width must be multiples of this (the SDXL VAE's scale factor).
SIZE_MULTIPLE = 8
# Default strengths: how far from the reference image img2img may go, and (as diffusers) nearly full for inpainting.
DEFAULT_IMG2IMG_STRENGTH = 0.75
DEFAULT_INPAINT_STRENGTH = 0.9999
_MAX_SEED = 2**32 - 1


def _check_size(name: str, value: object) -> int:
    expected = f"a positive multiple of {SIZE_MULTIPLE}"
    value = check_int(name, value, 1, expected=expected)
    if value % SIZE_MULTIPLE:
        raise ValueError(f"`{name}` must be {expected}, got {value!r}.")
    return value


def _check_prompts(prompt: object, negative_prompt: object, template: str | None) -> tuple[str, str | None]:
    """The full prompt (`prompt` put into `template`, or `prompt` itself without one) and the negative prompt
    (`None` for none) of a call."""
    if template is None:
        if not isinstance(prompt, str) or not prompt.strip():
            raise ValueError(f"`prompt` must be a non-empty string, got {prompt!r}.")
        full_prompt = prompt.strip()
    else:
        full_prompt = build_prompt(prompt, template)
    if negative_prompt is None:
        negative_prompt = DEFAULT_NEGATIVE_PROMPT
    elif not isinstance(negative_prompt, str):
        raise ValueError(f"`negative_prompt` must be a string or None, got {type(negative_prompt).__name__}.")
    return full_prompt, negative_prompt or None


def _mode_inputs(
    mode: str,
    size: tuple[int, int],
    strength: float | None,
    *,
    reference_image: Any,
    init_image: Any,
    mask: Any,
    control_image: Any,
    controlnet_conditioning_scale: float,
) -> dict[str, Any]:
    """The stock pipeline's arguments for a mode's inputs (checked), at output `size` `(height, width)`."""
    if strength is not None:
        if mode not in ("img2img", "inpaint"):
            raise ValueError("`strength` only applies with `reference_image` (img2img) or `init_image` (inpaint).")
        strength = check_number("strength", strength, 0.0, 1.0, exclusive_minimum=True, expected="in (0, 1]")
    height, width = size
    if mode == "img2img":
        reference = to_image_tensor(reference_image, "reference_image", single=True)
        # Periodic resampling keeps a tileable reference tileable. The stock img2img pipeline takes its size (and
        # the original / target size conditioning) from the image.
        image = resize_periodic(reference, size, "bicubic").clamp(0, 1)
        return {"image": image, "strength": DEFAULT_IMG2IMG_STRENGTH if strength is None else strength}
    if mode == "inpaint":
        image = to_image_tensor(init_image, "init_image", single=True)
        mask_tensor = to_mask_tensor(mask)
        if tuple(mask_tensor.shape[-2:]) != tuple(image.shape[-2:]):
            raise ValueError(
                f"`mask` must have the size of `init_image` {tuple(image.shape[-2:])}, got "
                f"{tuple(mask_tensor.shape[-2:])} (as (height, width))."
            )
        return {
            "image": image,
            "mask_image": mask_tensor,
            "strength": DEFAULT_INPAINT_STRENGTH if strength is None else strength,
            "height": height,
            "width": width,
        }
    if mode == "controlnet":
        control = to_image_tensor(control_image, "control_image", single=True)
        if tuple(control.shape[-2:]) != size:
            raise ValueError(
                f"`control_image` must be of size (height, width) = {size}, got {tuple(control.shape[-2:])}."
            )
        scale = check_number("controlnet_conditioning_scale", controlnet_conditioning_scale, expected="a number")
        return {"image": control, "controlnet_conditioning_scale": scale, "height": height, "width": width}
    return {"height": height, "width": width}


def _describe(estimator: object) -> str:
    from ..classic.estimator import MODEL_NAME, ClassicChordEstimator

    if isinstance(estimator, ClassicChordEstimator):
        return MODEL_NAME
    name = getattr(getattr(estimator, "config", None), "_name_or_path", None)
    return f"{type(estimator).__name__} ({name})" if name else type(estimator).__name__


class ChordMaterialGenerator:
    r"""Generates a tileable texture with SDXL and estimates its PBR material, in one object.

    Args:
        base_pipeline (`StableDiffusionXLPipeline`): The text-to-image pipeline; img2img, inpainting and ControlNet
            pipelines are derived from it with `from_pipe` (shared weights) when first needed.
        estimator (*optional*): Anything with `ChordPipeline`'s call shape (`estimator(image, output_type="pt")`
            returning a `ChordPipelineOutput`): a `ChordPipeline` with the real weights, or by default the weightless
            `ClassicChordEstimator` (labelled as such in the material's metadata).
        controlnet (`ControlNetModel`, *optional*): Enables `control_image` (e.g. a depth or edge map to follow).
        model_id (`str`, *optional*): Recorded in the metadata; defaults to the base pipeline's `_name_or_path`.

    IP-Adapter: load one with `generator.load_ip_adapter(...)` (diffusers' loader, under the generator's lock), then
    pass `ip_adapter_image` and `ip_adapter_scale`; requests without `ip_adapter_image` are unaffected by it.

    One generator may serve several threads: the calls that use its shared pipelines run one at a time (its lock),
    and the estimates of their textures run outside it.

    ```py
    >>> generator = ChordMaterialGenerator.from_pretrained("stabilityai/stable-diffusion-xl-base-1.0", device="cuda")
    >>> result = generator("weathered oak planks", seed=0)
    >>> result.material.save("oak")
    ```
    """

    def __init__(
        self,
        base_pipeline: StableDiffusionXLPipeline,
        estimator: Any | None = None,
        controlnet: Any | None = None,
        model_id: str | None = None,
    ):
        if not isinstance(base_pipeline, DiffusionPipeline) or not hasattr(base_pipeline, "unet"):
            raise ValueError(
                "`base_pipeline` must be a diffusers SDXL pipeline (e.g. StableDiffusionXLPipeline), got "
                f"{type(base_pipeline).__name__}."
            )
        if estimator is not None and not callable(estimator):
            raise ValueError(f"`estimator` must be callable like ChordPipeline, got {type(estimator).__name__}.")
        self.base = base_pipeline
        self._estimator = estimator
        self.controlnet = controlnet
        self.model_id = model_id or getattr(base_pipeline.config, "_name_or_path", None) or "unknown"
        self._derived: dict[Any, DiffusionPipeline] = {}
        self._neutral_ip_embeds: dict[bool, list[torch.Tensor]] = {}
        # Held while a call sets and uses what the shared pipelines keep (IP-Adapter scale, derived pipelines).
        self._lock = threading.RLock()
        self.last_seed: int | None = None

    @classmethod
    def from_pretrained(
        cls,
        model_id_or_folder: str,
        estimator: Any | None = None,
        controlnet: Any | None = None,
        device: str | torch.device | None = None,
        torch_dtype: torch.dtype | None = None,
        **kwargs: Any,
    ) -> ChordMaterialGenerator:
        """Loads an SDXL text-to-image pipeline (hub id or local folder; `kwargs` go to diffusers' `from_pretrained`,
        e.g. `variant="fp16"`). `controlnet` may be a `ControlNetModel` or its hub id / folder (`load_controlnet`:
        a missing one raises `ModelLoadError`)."""
        pipeline = StableDiffusionXLPipeline.from_pretrained(model_id_or_folder, torch_dtype=torch_dtype, **kwargs)
        if isinstance(controlnet, str):
            controlnet = load_controlnet(controlnet, dtype=torch_dtype)
        if device is not None:
            pipeline = pipeline.to(device)
            if controlnet is not None:
                controlnet = controlnet.to(device)
        return cls(pipeline, estimator=estimator, controlnet=controlnet, model_id=str(model_id_or_folder))

    # --- Pipelines --------------------------------------------------------------------------------------------------

    @property
    def estimator(self) -> Any:
        if self._estimator is None:
            from ..classic.estimator import ClassicChordEstimator

            self._estimator = ClassicChordEstimator()
        return self._estimator

    @property
    def img2img(self) -> StableDiffusionXLImg2ImgPipeline:
        return self.pipeline_for("img2img")

    @property
    def inpaint(self) -> StableDiffusionXLInpaintPipeline:
        return self.pipeline_for("inpaint")

    @property
    def controlnet_pipeline(self) -> StableDiffusionXLControlNetPipeline:
        return self.pipeline_for("controlnet")

    def pipeline_for(self, mode: str, controlnet: Any | None = None) -> DiffusionPipeline:
        """The stock pipeline that runs `mode` (derived from the base pipeline on first use, weights shared); for
        `"controlnet"`, the one with `controlnet` (default: the generator's), one derived pipeline per ControlNet."""
        if mode not in GENERATION_MODES:
            raise ValueError(f"`mode` must be one of {GENERATION_MODES}, got {mode!r}.")
        if mode == "text":
            return self.base
        controlnet = controlnet if controlnet is not None else self.controlnet
        if mode == "controlnet" and controlnet is None:
            raise ValueError(
                "`control_image` needs a ControlNet: pass `controlnet=...` or construct the generator with it."
            )
        key = (mode, id(controlnet)) if mode == "controlnet" else mode
        with self._lock:
            pipeline = self._derived.get(key)
            if pipeline is None or (mode == "controlnet" and pipeline.controlnet is not controlnet):
                if mode == "img2img":
                    pipeline = StableDiffusionXLImg2ImgPipeline.from_pipe(self.base)
                elif mode == "inpaint":
                    pipeline = StableDiffusionXLInpaintPipeline.from_pipe(self.base)
                else:
                    pipeline = StableDiffusionXLControlNetPipeline.from_pipe(self.base, controlnet=controlnet)
                # Pipelines derived later follow the progress-bar settings given to the generator.
                pipeline.set_progress_bar_config(**getattr(self.base, "_progress_bar_config", {}))
                self._derived[key] = pipeline
            # An IP-Adapter loaded on the base after the derivation registered its image encoder there only.
            for name in ("image_encoder", "feature_extractor"):
                base_value = getattr(self.base, name, None)
                if hasattr(pipeline, name) and getattr(pipeline, name) is not base_value:
                    pipeline.register_modules(**{name: base_value})
        return pipeline

    def set_progress_bar_config(self, **kwargs: Any) -> None:
        with self._lock:
            self.base.set_progress_bar_config(**kwargs)
            for pipeline in self._derived.values():
                pipeline.set_progress_bar_config(**kwargs)

    @property
    def has_ip_adapter(self) -> bool:
        """Whether an IP-Adapter is loaded into the (shared) UNet."""
        unet = self.base.unet
        return getattr(unet, "encoder_hid_proj", None) is not None and (
            getattr(unet.config, "encoder_hid_dim_type", None) == "ip_image_proj"
        )

    def load_ip_adapter(self, reference: str = DEFAULT_IP_ADAPTER, device: str | torch.device | None = None) -> None:
        """Loads the SDXL IP-Adapter (`chord_pipeline.pipelines.generation.loaders.load_ip_adapter`: a hub id or a
        folder; raises `ModelLoadError`) into the shared UNet, between requests (under the generator's lock), unless
        one is loaded. Requests without `ip_adapter_image` are unaffected by it."""
        with self._lock:
            if self.has_ip_adapter:
                return
            load_ip_adapter(self.base, reference)
            if device is not None:
                self.base.to(device)
            self._neutral_ip_embeds.clear()

    # --- Generation -------------------------------------------------------------------------------------------------

    def generate_texture(
        self,
        prompt: str,
        negative_prompt: str | None = None,
        template: str | None = TEXTURE_PROMPT_TEMPLATE,
        seed: int | None = None,
        num_inference_steps: int = 30,
        guidance_scale: float = 5.0,
        height: int = 1024,
        width: int = 1024,
        seamless: bool = True,
        reference_image: Any | None = None,
        strength: float | None = None,
        control_image: Any | None = None,
        controlnet_conditioning_scale: float = 1.0,
        controlnet: Any | None = None,
        mask: Any | None = None,
        init_image: Any | None = None,
        ip_adapter_image: Any | None = None,
        ip_adapter_scale: float | None = None,
        latents: torch.Tensor | None = None,
        output_type: str = "pil",
        callback_on_step_end: Callable[..., Any] | None = None,
        callback_on_step_end_tensor_inputs: list[str] | None = None,
        return_dict: bool = False,
    ) -> PIL.Image.Image | torch.Tensor | np.ndarray | GeneratedTexture:
        r"""Generates one texture with the stock SDXL pipeline the inputs call for.

        The mode follows from the inputs: `"text"` (prompt only), `"img2img"` (`reference_image`, changed by
        `strength`), `"inpaint"` (`init_image` repainted where `mask` is white) or `"controlnet"` (`control_image`,
        needs the generator's `controlnet`). They do not combine, except IP-Adapter with any of them.

        Args:
            prompt (`str`): The texture's subject (`"mossy cobblestones"`), put into `template`; the full prompt when
                `template=None`.
            negative_prompt (`str`, *optional*): Defaults to `DEFAULT_NEGATIVE_PROMPT`; `""` for none.
            template (`str`, *optional*): A prompt with `{subject}`; defaults to `TEXTURE_PROMPT_TEMPLATE`.
            seed (`int`, *optional*): Seeds a `torch.Generator`; drawn at random when `None` (see `__call__` or
                `last_seed` to read it back).
            num_inference_steps, guidance_scale: As in diffusers.
            height, width (`int`, default 1024): Output size, multiples of 8. In img2img the reference image is
                resized to it (periodically, so a tileable reference stays tileable).
            seamless (`bool`, defaults to `True`): Circular padding during this call (the texture tiles).
            reference_image: Image for img2img. strength (`float`, *optional*): In (0, 1]; defaults to 0.75 for
                img2img and 0.9999 for inpainting; only valid with `reference_image` or `init_image`.
            control_image: The ControlNet condition, of size (`height`, `width`).
            controlnet_conditioning_scale (`float`): As in diffusers.
            controlnet (`ControlNetModel`, *optional*): The ControlNet of this call (default: the generator's).
            mask, init_image: Inpainting: the image and its mask (white = repaint), of the same size.
            ip_adapter_image, ip_adapter_scale: Conditioning on an image through an IP-Adapter loaded beforehand
                with `generator.load_ip_adapter(...)`; the scale defaults to 1 (every call sets its own).
            latents (`torch.Tensor`, *optional*): Initial noise `[1, 4, height / 8, width / 8]` (with SDXL's VAE), as
                in diffusers (in img2img the stock pipeline takes it as the already-noised start).
            output_type (`str`): `"pil"` (a `PIL.Image.Image`), `"pt"` (`[1, 3, H, W]` in [0, 1]) or `"np"`
                (`[1, H, W, 3]`).
            callback_on_step_end, callback_on_step_end_tensor_inputs: Passed to the stock pipeline.
            return_dict (`bool`, defaults to `False`): Return a `GeneratedTexture` (the images with their seed,
                prompt, mode and settings) instead of the texture alone.
        """
        full_prompt, negative = _check_prompts(prompt, negative_prompt, template)
        height, width = _check_size("height", height), _check_size("width", width)
        check_int("num_inference_steps", num_inference_steps, 1, expected="a positive integer")
        check_number("guidance_scale", guidance_scale, 0.0, expected="a non-negative number")
        check_bool("seamless", seamless)
        if output_type not in OUTPUT_TYPES:
            raise ValueError(f"`output_type` must be one of {OUTPUT_TYPES}, got {output_type!r}.")
        if seed is None:
            seed = random.SystemRandom().randint(0, _MAX_SEED)
        check_int("seed", seed, 0, _MAX_SEED, expected=f"an integer in [0, {_MAX_SEED}] or None")
        mode = self._mode(reference_image, control_image, mask, init_image, controlnet)
        pipeline = self.pipeline_for(mode, controlnet)

        kwargs = _mode_inputs(
            mode,
            (height, width),
            strength,
            reference_image=reference_image,
            init_image=init_image,
            mask=mask,
            control_image=control_image,
            controlnet_conditioning_scale=controlnet_conditioning_scale,
        )
        if "strength" in kwargs and int(num_inference_steps * kwargs["strength"]) < 1:
            # The stock pipelines denoise int(steps * strength) steps; zero steps fails deep in the VAE decode.
            raise ValueError(
                f"`num_inference_steps` x `strength` must be at least 1 step, got {num_inference_steps} x "
                f"{kwargs['strength']}: raise `num_inference_steps` or `strength`."
            )
        if latents is not None:
            expected = (1, pipeline.unet.config.in_channels, height // pipeline.vae_scale_factor)
            expected += (width // pipeline.vae_scale_factor,)
            if not isinstance(latents, torch.Tensor) or tuple(latents.shape) != expected:
                shape = tuple(latents.shape) if isinstance(latents, torch.Tensor) else type(latents).__name__
                raise ValueError(f"`latents` must be a tensor of shape {expected}, got {shape}.")
            kwargs["latents"] = latents
        if ip_adapter_scale is not None or ip_adapter_image is not None:
            ip_adapter_scale = self._check_ip_adapter(ip_adapter_image, ip_adapter_scale)
        if callback_on_step_end is not None:
            kwargs["callback_on_step_end"] = callback_on_step_end
            if callback_on_step_end_tensor_inputs is not None:
                kwargs["callback_on_step_end_tensor_inputs"] = callback_on_step_end_tensor_inputs

        generator = torch.Generator().manual_seed(seed)
        with self._lock, seamless_scope(pipeline, enabled=seamless):
            kwargs.update(self._ip_adapter_kwargs(pipeline, ip_adapter_image, ip_adapter_scale, guidance_scale))
            result = pipeline(
                prompt=full_prompt,
                negative_prompt=negative,
                num_inference_steps=num_inference_steps,
                guidance_scale=float(guidance_scale),
                generator=generator,
                output_type=output_type,
                **kwargs,
            )
            self.last_seed = seed
        settings = {
            "steps": num_inference_steps,
            "guidance": float(guidance_scale),
            "height": height,
            "width": width,
            "seamless": seamless,
        }
        if "strength" in kwargs:
            settings["strength"] = kwargs["strength"]
        if ip_adapter_scale is not None:
            settings["ip_adapter_scale"] = ip_adapter_scale
        generation = GeneratedTexture(result.images, seed, full_prompt, negative, mode, settings)
        if return_dict:
            return generation
        return generation.images[0] if output_type == "pil" else generation.images

    def __call__(
        self,
        prompt: str,
        *,
        estimator_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> GenerationOutput:
        """Generates a texture (arguments as `generate_texture`, except `output_type`) and estimates its material.

        Args:
            estimator_kwargs (`dict`, *optional*): Extra arguments of the estimator's call (e.g.
                `processing_resolution`).

        Returns:
            `GenerationOutput`: the texture, its `Material` (metadata: prompt, negative prompt, seed, mode, steps,
            guidance, size, seamless, model id, estimator) and how it was made.
        """
        if "output_type" in kwargs:
            raise ValueError("`output_type` is not an argument of `__call__` (it returns a texture and a Material).")
        if estimator_kwargs is not None and not isinstance(estimator_kwargs, dict):
            raise ValueError(f"`estimator_kwargs` must be a dict, got {type(estimator_kwargs).__name__}.")
        generation = self.generate_texture(prompt, output_type="pt", return_dict=True, **kwargs)
        image = generation.images.float().cpu().clamp(0, 1)  # [1, 3, H, W]
        estimator = self.estimator
        estimation = estimator(image, output_type="pt", **(estimator_kwargs or {}))
        metadata = {**generation.record(), "model": self.model_id, "estimator": _describe(estimator)}
        material = estimation.to_materials(tileable=generation.settings["seamless"], metadata=metadata)[0]
        return generation.output(to_pil(image[0]), material, metadata)

    def edit(self, material: Material, texture: Any, mask: Any, prompt: str, **kwargs: Any) -> GenerationOutput:
        """Repaints the masked region of `material`'s texture with `prompt` and merges the re-estimated material in;
        away from the feathered mask every map stays bit-identical. Arguments as `edit_material` (`feather`,
        `estimator_kwargs`, and `generate_texture`'s `seed`, `num_inference_steps`, `strength`, ...)."""
        return edit_material(self, material, texture, mask, prompt, **kwargs)

    # --- Internals --------------------------------------------------------------------------------------------------

    def _mode(self, reference_image: Any, control_image: Any, mask: Any, init_image: Any, controlnet: Any) -> str:
        given = [
            name
            for name, value in (
                ("reference_image", reference_image),
                ("control_image", control_image),
                ("init_image", init_image),
            )
            if value is not None
        ]
        if len(given) > 1:
            raise ValueError(f"`{given[1]}` cannot be combined with `{given[0]}`: give one mode's inputs.")
        if (mask is None) != (init_image is None):
            missing = "mask" if mask is None else "init_image"
            raise ValueError(f"`{missing}` is required for inpainting (give both `init_image` and `mask`).")
        if init_image is not None:
            return "inpaint"
        if reference_image is not None:
            return "img2img"
        if control_image is not None:
            if controlnet is None and self.controlnet is None:
                raise ValueError(
                    "`control_image` needs a ControlNet: pass `controlnet=...` or construct the generator with it."
                )
            return "controlnet"
        if controlnet is not None:
            raise ValueError("`controlnet` only applies with `control_image`.")
        return "text"

    def _check_ip_adapter(self, image: Any, scale: float | None) -> float:
        if not self.has_ip_adapter:
            raise ValueError(
                "`ip_adapter_scale` / `ip_adapter_image` need an IP-Adapter: load one first with "
                "`generator.load_ip_adapter(...)`."
            )
        if image is None:
            raise ValueError("`ip_adapter_image` is required with an IP-Adapter (the image to condition on).")
        if scale is None:
            return 1.0
        return check_number("ip_adapter_scale", scale, 0.0, expected="a non-negative number")

    def _ip_adapter_kwargs(
        self, pipeline: DiffusionPipeline, image: Any, scale: float | None, guidance_scale: float
    ) -> dict[str, Any]:
        """This call's IP-Adapter arguments, its scale set on the shared UNet (under the lock): the image at its
        scale, or, on a generator with an adapter and a call without an image, zero embeddings at scale 0 (diffusers
        skips an adapter at scale 0: the UNet computes what it would without one)."""
        if not self.has_ip_adapter:
            return {}
        if image is not None:
            pipeline.set_ip_adapter_scale(scale)
            return {"ip_adapter_image": image}
        pipeline.set_ip_adapter_scale(0.0)
        guided = guidance_scale > 1 and pipeline.unet.config.time_cond_proj_dim is None
        if guided not in self._neutral_ip_embeds:
            # The shapes the pipeline expects, from one encode of a grey image; the values are never used.
            grey = PIL.Image.new("RGB", (224, 224), (128, 128, 128))
            embeds = pipeline.prepare_ip_adapter_image_embeds(grey, None, pipeline._execution_device, 1, guided)
            self._neutral_ip_embeds[guided] = [torch.zeros_like(e) for e in embeds]
        return {"ip_adapter_image_embeds": self._neutral_ip_embeds[guided]}
