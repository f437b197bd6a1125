"""ChordPipeline: PBR material estimation from a texture image with a chain of single-step diffusion predictions."""

import contextvars
import itertools
import math
import os
from collections.abc import Callable
from pathlib import Path

import torch
from diffusers import AutoencoderKL, DDIMScheduler, DiffusionPipeline
from diffusers.utils import logging, replace_example_docstring

from ...maps import CHAIN_STEPS, SD2_PROMPT_TOKEN_IDS, TARGET_PROMPTS, TARGETS, pack_rou_met
from ...models.configs import (
    CHORD_SCHEDULER_CONFIG,
    PROMPT_LENGTH,
    SD2_PAD_TOKEN_ID,
    SD21_BASE_TEXT_ENCODER_CONFIG,
    SD21_BASE_UNET_CONFIG,
    SD21_BASE_VAE_CONFIG,
)
from ...models.lego_unet import LegoUNet2DConditionModel
from ...models.official_checkpoint import resolve_checkpoint
from ...models.seamless import padding_scope, set_conv_padding
from ...models.upsampling import set_fast_upsampling
from ...physics.grid_search import search_roughness_metalness
from ...physics.irradiance import approximate_irradiance
from ...physics.lighting import estimate_light_direction
from ...physics.occlusion import DEFAULT_AMBIENT_OCCLUSION_STRENGTH

# What both estimators share lives in `estimation` (no diffusers there, so the classic estimator starts fast).
from .estimation import (
    NON_PERIODIC_PADDING,
    PADDING_MODES,
    PADDING_PLAN,
    ChainInterrupted,
    ChordPipelineOutput,
    PaddingMode,
    check_ambient_occlusion_strength,
    check_estimation_arguments,
    check_tileable_override,
    finalize_chain_output,
    prepare_estimation_inputs,
)
from .image_processor import ChordImageProcessor, PipelineImageInput

logger = logging.get_logger(__name__)
# The pipelines (by id) whose current call on this thread a callback interrupted (`ChordPipeline.interrupt`).
_INTERRUPTED: contextvars.ContextVar[frozenset[int]] = contextvars.ContextVar("chord_interrupted", default=frozenset())

EXAMPLE_DOC_STRING = """
Examples:
```py
>>> import torch
>>> from chord_pipeline import ChordPipeline, load_image

>>> pipe = ChordPipeline.from_official_checkpoint("Ubisoft/ubisoft-laforge-chord", torch_dtype=torch.bfloat16)
>>> pipe = pipe.to("cuda")
>>> output = pipe(load_image("texture.png"), output_type="pt")
>>> material = output.to_materials()[0]
>>> material.save("texture_material")
```
"""


class ChordPipeline(DiffusionPipeline):
    r"""
    Pipeline for PBR material estimation with Chord (chain of rendering decomposition).

    Three single-step predictions of one LEGO-conditioned UNet, in order: basecolor from the image; normal from the
    image and the approximate irradiance `image / basecolor`; roughness and metalness from the image and a per-pixel
    grid search under the estimated light. Height is integrated from the normal, and ambient occlusion computed from
    that height (not predicted by the network).

    Args:
        unet (`LegoUNet2DConditionModel`): The shared UNet with its LEGO blocks and stored prompt embeddings.
        vae (`AutoencoderKL`): Encodes images to latents and decodes predictions.
        scheduler (`DDIMScheduler`): The v-prediction schedule (zero terminal SNR); only its t = T step is used.
        padding (`str`, defaults to `"seamless"`): How convolutions pad: `"seamless"` (periodic everywhere, maps
            tile), `"zeros"` (exactly the reference demo) or `"circular"` (exactly the reference ComfyUI node).
        grid_search_view (`str`, defaults to `"perspective"`): Camera of the roughness/metalness search; Chord v1 was
            trained with `"perspective"`. `"orthographic"` makes the search shift-invariant (a deviation).
    """

    model_cpu_offload_seq = "unet->vae"

    def __init__(
        self,
        unet: LegoUNet2DConditionModel,
        vae: AutoencoderKL,
        scheduler: DDIMScheduler,
        padding: str = "seamless",
        grid_search_view: str = "perspective",
    ):
        super().__init__()
        self.register_modules(unet=unet, vae=vae, scheduler=scheduler)
        self.register_to_config(
            padding=padding,
            grid_search_view=grid_search_view,
        )
        self.image_processor = ChordImageProcessor()
        self.set_padding(padding)

    # ------------------------------------------------------------------------------------------------------------
    # Properties derived from the configs

    @property
    def vae_scale_factor(self) -> int:
        return 2 ** (len(self.vae.config.block_out_channels) - 1)

    @property
    def size_multiple(self) -> int:
        """Image sizes must be multiples of this: the VAE's and the UNet's strides together."""
        return self.vae_scale_factor * 2**self.unet.num_upsamplers

    def set_memory_format(self, memory_format: torch.memory_format = torch.channels_last) -> None:
        """Lays out the UNet's and the VAE's convolution weights in `memory_format` (in place).

        `torch.channels_last` (what `from_official_checkpoint` and `from_pretrained` give; the constructor leaves the
        modules it is given as they are, e.g. while they train) is the layout oneDNN and cuDNN convolve fastest, and
        it carries through the chain: each convolution's output keeps its weight's layout, and the periodic padding
        keeps its input's (`chord_pipeline.models.seamless.periodic_pad`). On this project's 2-core AVX-512 CPU it
        makes the real-size VAE decode 1.7x and the UNet 2.2x faster in float32 (README, Performance); results
        differ from `torch.contiguous_format` by float rounding only.
        """
        if memory_format not in (torch.channels_last, torch.contiguous_format):
            raise ValueError(
                f"`memory_format` must be torch.channels_last or torch.contiguous_format, got {memory_format!r}."
            )
        for module in (self.unet, self.vae):
            module.to(memory_format=memory_format)

    def set_fast_upsampling(self, enabled: bool = True) -> None:
        """Computes the UNet's and the VAE decoder's upsamplers (nearest 2x, then a 3x3 convolution) in the sub-pixel
        form, four 2x2 convolutions at the input's resolution (`chord_pipeline.models.upsampling`): the same function
        for 16/36 of the multiply-adds, float rounding aside. `from_official_checkpoint` and `from_pretrained` turn
        it on (as they set the memory format); `enabled=False` restores the original computation."""
        for module in (self.unet, self.vae):
            set_fast_upsampling(module, enabled)

    def compile_networks(self, **compile_kwargs) -> None:
        """Compiles the UNet and the VAE's encoder and decoder with `torch.compile`, in place (`nn.Module.compile`:
        the modules, their names and state dicts stay as they are).

        Worth it for many calls at one size (a batch of textures on a GPU): each new image size, padding mode and
        each of the chain's three targets compiles once, and the first call pays for all of them. On this
        project's 2-core CPU the inductor compilation of even the tiny test model's three targets took about 7
        minutes (under load), and the convolutions are oneDNN's either way, so on a CPU it is not expected to repay
        its compile time for a few images (not measured at real size; README, Performance). Results differ from
        eager by float rounding only.

        Args:
            **compile_kwargs: Passed to `torch.compile` (`mode="max-autotune"`, `backend=...`, `dynamic=...`).
        """
        for module in (self.unet, self.vae.encoder, self.vae.decoder):
            module.compile(**compile_kwargs)

    def set_padding(self, padding: PaddingMode) -> None:
        """Makes `padding` the pipeline's default (its config) and switches the VAE and UNet convolutions to it in
        place, for direct use of the modules (training, `encode` / `predict`). A call's own `padding` argument
        switches nothing (`padding_scope`)."""
        vae_mode, hand_pad, unet_mode = PADDING_PLAN[_check_padding(padding)]
        set_conv_padding(self.vae, vae_mode, hand_pad=hand_pad)
        set_conv_padding(self.unet, unet_mode, hand_pad=False)
        self.register_to_config(padding=padding)

    def _call_padding(self, padding: str | None, tileable: bool | None) -> str:
        """The preset of one call, from its `padding` and `tileable` arguments and the config."""
        if padding is None:
            padding = NON_PERIODIC_PADDING if tileable is False and self.config.padding == "seamless" else None
        padding = _check_padding(self.config.padding if padding is None else padding)
        if tileable is not None and tileable != (padding == "seamless"):
            raise ValueError(
                f"`tileable={tileable}` contradicts `padding={padding!r}`: only the 'seamless' preset wraps around."
            )
        return padding

    def padding_scope(self, padding: PaddingMode | None = None):
        """A context in which the VAE and the UNet pad as the preset `padding` says (default: the config's), for
        this thread only: the modules are not switched, so concurrent calls with other paddings are unaffected."""
        vae_mode, hand_pad, unet_mode = PADDING_PLAN[_check_padding(padding or self.config.padding)]
        return padding_scope((self.vae, vae_mode, hand_pad), (self.unet, unet_mode, False))

    # ------------------------------------------------------------------------------------------------------------
    # Building blocks of the chain

    def encode(self, image: torch.Tensor) -> torch.Tensor:
        """`[B, 1 or 3, H, W]` in [0, 1] -> scaled latent `[B, 4, H/f, W/f]`, the posterior mean (reference sec. 2)."""
        return encode_image(self.vae, image.to(self._execution_device))

    def decode(self, latent: torch.Tensor) -> torch.Tensor:
        """Scaled latent -> image `[B, 3, H, W]` float32 in [0, 1]."""
        return decode_latent(self.vae, latent)

    def predict(self, target: str, conditions: dict[str, torch.Tensor]) -> torch.Tensor:
        """One single-step chain prediction (reference section 3), decoded: `[B, 3, H, W]` float32 in [0, 1]."""
        return self.decode(single_step_latent(self.unet, self.scheduler, target, conditions))

    def run_chain(
        self,
        image: torch.Tensor,
        light_direction: torch.Tensor | None = None,
        grid_search_view: str = "perspective",
        progress=None,
        on_step: Callable[[str, dict[str, torch.Tensor]], None] | None = None,
    ) -> dict[str, torch.Tensor]:
        """The three chain steps on a batch at processing size, `[B, 3, H, W]` in [0, 1]; returns the raw decoded maps
        and intermediates (`basecolor`, `approxIrr`, `light_direction`, `normal`, `approxRM`, `rou_met`). `on_step`
        as in `run_chord_chain`, after the progress bar advances."""
        image = image.to(device=self._execution_device, dtype=torch.float32)

        def after_step(target: str, chain: dict[str, torch.Tensor]) -> None:
            _advance(progress)
            if on_step is not None:
                on_step(target, chain)

        return run_chord_chain(image, self.encode, self.predict, light_direction, grid_search_view, on_step=after_step)

    @property
    def interrupt(self) -> bool:
        """Whether a `callback_on_step_end` asked this call to stop (`pipe._interrupt = True`, as in diffusers). It is
        the calling thread's own: a call on another thread over the same pipeline is not stopped."""
        return id(self) in _INTERRUPTED.get()

    @property
    def _interrupt(self) -> bool:
        return self.interrupt

    @_interrupt.setter
    def _interrupt(self, value: bool) -> None:
        current = _INTERRUPTED.get()
        _INTERRUPTED.set(current | {id(self)} if value else current - {id(self)})

    # ------------------------------------------------------------------------------------------------------------
    # The call

    def check_inputs(
        self,
        images: torch.Tensor,
        processing_resolution: int,
        light_direction: torch.Tensor | None,
        batch_size: int,
        output_type: str,
        grid_search_view: str,
        tile_overlap: float,
    ) -> None:
        """Validates every argument, raising a `ValueError` that names it; converts nothing (the image processor
        made `images`, `[N, 3, H, W]`, from the call's input)."""
        check_estimation_arguments(images, processing_resolution, light_direction, output_type, grid_search_view)
        if processing_resolution and processing_resolution % self.size_multiple:
            raise ValueError(
                f"`processing_resolution` must be a multiple of {self.size_multiple} (the networks' total stride), "
                f"got {processing_resolution}."
            )
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"`batch_size` must be a positive integer, got {batch_size!r}.")
        if not isinstance(tile_overlap, (int, float)) or not 0.0 <= tile_overlap < 0.9:
            raise ValueError(f"`tile_overlap` must be a fraction in [0, 0.9), got {tile_overlap!r}.")

    @torch.no_grad()
    @replace_example_docstring(EXAMPLE_DOC_STRING)
    def __call__(
        self,
        image: PipelineImageInput,
        processing_resolution: int | None = 1024,
        light_direction: torch.Tensor | None = None,
        batch_size: int = 1,
        tiled: bool = False,
        tile_overlap: float = 0.25,
        grid_search_view: str | None = None,
        output_type: str = "np",
        return_dict: bool = True,
        ambient_occlusion_strength: float = DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
        tileable: bool | None = None,
        padding: PaddingMode | None = None,
        callback_on_step_end: Callable[..., dict[str, torch.Tensor] | None] | None = None,
        callback_on_step_end_tensor_inputs: list[str] | None = None,
    ) -> ChordPipelineOutput | tuple:
        r"""
        Estimates the PBR material of each image.

        Args:
            image (`PIL.Image.Image`, `np.ndarray`, `torch.Tensor` or a list of them): Texture image(s), sRGB. Tensors
                `[C,H,W]`/`[B,C,H,W]` in [0, 1]; arrays `[H,W,C]`/`[B,H,W,C]` (uint8, uint16 or float). Images of a
                list must share one size.
            processing_resolution (`int`, *optional*, defaults to 1024): Longer edge the chain runs at (a multiple of
                the networks' stride); `None` or `0` means the native resolution (a tileable input resampled
                periodically to the nearest multiples of the stride, others padded; both brought back). Outputs
                always come back at the input's size.
            light_direction (`torch.Tensor`, *optional*): `[3]` or `[B, 3]`, the light in the renderer's frame; by
                default estimated per image from the approximate irradiance.
            batch_size (`int`, defaults to 1): Images per network pass.
            tiled (`bool`, defaults to `False`): For inputs larger than the processing resolution, estimate at the
                native resolution in overlapping tiles of the processing resolution (wrapping around the borders with
                `padding="seamless"`), blended, with one light direction for the whole image. Keeps the detail of 2K-4K
                textures.
            tile_overlap (`float`, defaults to 0.25): Overlap between neighbouring tiles, as a fraction of a tile.
            grid_search_view (`str`, *optional*): `"perspective"` or `"orthographic"`; defaults to the config's.
            output_type (`str`, defaults to `"np"`): `"pil"`, `"np"` or `"pt"`.
            return_dict (`bool`, defaults to `True`): Return a `ChordPipelineOutput` instead of a tuple.
            ambient_occlusion_strength (`float`, defaults to 1.0): Strength of the ambient occlusion computed from the
                integrated height (not estimated by the network): the exponent on the horizon-based visibility
                (`chord_pipeline.physics.occlusion.ambient_occlusion`); 0 means no ambient occlusion map.
            tileable (`bool`, *optional*): `False` for an input that does not tile: this call runs without
                wrap-around (`padding` defaults to `NON_PERIODIC_PADDING` instead of the seamless preset). `None` (the
                default): as the padding preset says. `True` needs the `"seamless"` preset.
            padding (`str`, *optional*): The padding preset of this call (see the class docstring); defaults to the
                config's. Only this call pads so: the modules are not switched (`padding_scope`), so calls on other
                threads keep theirs.
            callback_on_step_end (`Callable`, *optional*): Called after each chain step (three per image or tile)
                as in diffusers, `callback_on_step_end(pipe, step_index, target, callback_kwargs)`: `target` is the
                map just predicted (`"basecolor"`, `"normal"`, `"rou_met"`) and `callback_kwargs` holds the tensors
                of the chain named in `callback_on_step_end_tensor_inputs` (decoded maps and intermediates, at
                processing size). The dict it returns replaces those tensors for the rest of the chain. Setting
                `pipe._interrupt = True` in it stops the call after that step with `ChainInterrupted` (a material
                needs every step, so nothing partial is returned); so does raising any exception.
            callback_on_step_end_tensor_inputs (`list[str]`, *optional*): Defaults to the three maps.

        Examples:

        Returns:
            `ChordPipelineOutput` or `tuple`: the maps at the input's size (see `ChordPipelineOutput`); a tuple
            `(basecolor, normal, roughness, metalness, height, light_direction[, ambient_occlusion])` when
            `return_dict` is `False` (the ambient occlusion last, and only when its strength is not 0).
        """
        # 0. Defaults from the config, and checks.
        if processing_resolution is None:
            processing_resolution = 0
        if grid_search_view is None:
            grid_search_view = self.config.grid_search_view
        images, light = prepare_estimation_inputs(image, light_direction)  # [N,3,H,W], [N,3] or None
        self.check_inputs(
            images, processing_resolution, light, batch_size, output_type, grid_search_view, tile_overlap
        )
        light_direction = light
        check_ambient_occlusion_strength(ambient_occlusion_strength)
        padding = self._call_padding(padding, check_tileable_override(tileable))
        periodic = padding == "seamless"
        num_images, _, height, width = images.shape

        on_step = self._step_callback(callback_on_step_end, callback_on_step_end_tensor_inputs)

        # 1. Choose how to run: whole images at a processing size, or tiles at native size.
        use_tiles = tiled and processing_resolution and max(height, width) > processing_resolution
        self._interrupt = False
        try:
            with self.padding_scope(padding):
                if use_tiles:
                    maps = self._run_tiled(
                        images,
                        processing_resolution,
                        light_direction,
                        tile_overlap,
                        grid_search_view,
                        periodic,
                        on_step,
                    )
                else:
                    maps = self._run_whole(
                        images, processing_resolution, light_direction, batch_size, grid_search_view, periodic, on_step
                    )
        finally:
            self._interrupt = False

        # 2. Post-processing (reference section 8), height, ambient occlusion, output format.
        output = finalize_chain_output(maps, periodic, output_type, ambient_occlusion_strength)
        self.maybe_free_model_hooks()
        return output if return_dict else output.to_tuple()

    def _step_callback(self, callback: Callable | None, tensor_inputs: list[str] | None):
        """The `on_step` of one call: `callback_on_step_end` with the chain's tensors, then the interrupt check."""
        if callback is None:
            return None
        if not callable(callback):
            raise ValueError(f"`callback_on_step_end` must be callable, got {type(callback).__name__}.")
        names = list(TARGETS) if tensor_inputs is None else tensor_inputs
        allowed = (*TARGETS, "approxIrr", "approxRM", "light_direction")
        if isinstance(names, str) or any(name not in allowed for name in names):
            raise ValueError(f"`callback_on_step_end_tensor_inputs` must name chain tensors {allowed}, got {names!r}.")
        steps = itertools.count()
        timestep = self.scheduler.config.num_train_timesteps - 1

        def on_step(target: str, chain: dict[str, torch.Tensor]) -> None:
            step = next(steps)
            outputs = callback(self, step, target, {name: chain[name] for name in names if name in chain}) or {}
            chain.update({name: value for name, value in outputs.items() if name in names and name in chain})
            if self.interrupt:
                raise ChainInterrupted(f"interrupted after step {step} ({target}; the chain runs at t = {timestep})")

        return on_step

    def _run_whole(
        self,
        images: torch.Tensor,
        processing_resolution: int,
        light_direction: torch.Tensor | None,
        batch_size: int,
        grid_search_view: str,
        periodic: bool,
        on_step: Callable | None = None,
    ) -> dict[str, torch.Tensor]:
        """Runs the chain on whole images at the processing size, returning the maps at the input size.

        The networks need sizes that are multiples of their stride. A tileable input is resampled periodically to one
        (at native resolution: the nearest multiples of its size) and back, so the networks see its own period; a
        wrap-around pad to the next multiple would make them see a torus of the wrong period. Other inputs are padded
        by replication at native resolution, then cropped back."""
        num_images, _, height, width = images.shape
        if processing_resolution:
            size = self.image_processor.processing_size(height, width, processing_resolution, self.size_multiple)
            work, padding = self.image_processor.resize(images, size, periodic), (0, 0)
        elif periodic:
            size = self.image_processor.native_size(height, width, self.size_multiple)
            work, padding = self.image_processor.resize(images, size, periodic), (0, 0)
        else:
            work, padding = self.image_processor.pad_to_multiple(images, self.size_multiple, periodic)
        outputs: dict[str, list[torch.Tensor]] = {}
        num_batches = math.ceil(num_images / batch_size)
        with self.progress_bar(total=num_batches * len(CHAIN_STEPS)) as progress:
            for start in range(0, num_images, batch_size):
                chunk = slice(start, start + batch_size)
                light = light_direction[chunk] if light_direction is not None else None
                raw = self.run_chain(work[chunk], light, grid_search_view, progress, on_step)
                for name in (*TARGETS, "light_direction"):
                    outputs.setdefault(name, []).append(raw[name].float().cpu())
        maps = {name: torch.cat(values) for name, values in outputs.items()}
        for name in TARGETS:
            restored = self.image_processor.unpad(maps[name], padding)
            maps[name] = self.image_processor.resize(restored, (height, width), periodic)
        return maps

    def _run_tiled(
        self,
        images: torch.Tensor,
        processing_resolution: int,
        light_direction: torch.Tensor | None,
        tile_overlap: float,
        grid_search_view: str,
        periodic: bool,
        on_step: Callable | None = None,
    ) -> dict[str, torch.Tensor]:
        """Overlapping tiles at native resolution, blended with smooth weights; one light for the whole image."""
        multiple = self.size_multiple
        num_images, _, height, width = images.shape
        if light_direction is None:
            # One light per image, from a whole-image basecolor pass at the processing resolution.
            size = self.image_processor.processing_size(height, width, processing_resolution, multiple)
            small = self.image_processor.resize(images, size, periodic).to(self._execution_device)
            basecolor = torch.cat([self.predict("basecolor", {"render": self.encode(item[None])}) for item in small])
            light_direction = estimate_light_direction(approximate_irradiance(small, basecolor))
        # Work at the native size rounded to the networks' multiple (a resize, so tileable images keep tiling).
        work_size = self.image_processor.native_size(height, width, multiple)
        work = self.image_processor.resize(images, work_size, periodic)
        tile = processing_resolution
        plans = [_tile_offsets(edge, min(tile, edge), tile_overlap, multiple, periodic) for edge in work_size]
        window = _blend_window(min(tile, work_size[0]), min(tile, work_size[1]))  # [th,tw]
        sums = {name: torch.zeros(num_images, 3, *work_size) for name in TARGETS}
        weights = torch.zeros(1, 1, *work_size)
        with self.progress_bar(total=num_images * len(plans[0]) * len(plans[1]) * len(CHAIN_STEPS)) as progress:
            for row in plans[0]:
                for col in plans[1]:
                    rows = torch.arange(row, row + window.shape[0]) % work_size[0]
                    cols = torch.arange(col, col + window.shape[1]) % work_size[1]
                    crop = work[:, :, rows][:, :, :, cols]
                    for index in range(num_images):
                        raw = self.run_chain(
                            crop[index : index + 1],
                            light_direction[index : index + 1],
                            grid_search_view,
                            progress,
                            on_step,
                        )
                        for name in sums:
                            contribution = raw[name].float().cpu() * window
                            sums[name][index : index + 1, :, rows[:, None], cols[None, :]] += contribution
                    weights[:, :, rows[:, None], cols[None, :]] += window
        maps = {
            name: self.image_processor.resize(total / weights, (height, width), periodic)
            for name, total in sums.items()
        }
        maps["light_direction"] = light_direction.float().cpu()
        return maps

    # ------------------------------------------------------------------------------------------------------------
    # Loading the published weights

    @classmethod
    def from_pretrained(cls, pretrained_model_name_or_path, **kwargs) -> "ChordPipeline":
        """`DiffusionPipeline.from_pretrained`, with the networks laid out channels-last (`set_memory_format`) and
        their upsamplers in the sub-pixel form (`set_fast_upsampling`)."""
        pipe = super().from_pretrained(pretrained_model_name_or_path, **kwargs)
        pipe.set_memory_format(torch.channels_last)
        pipe.set_fast_upsampling(True)
        return pipe

    @classmethod
    def from_official_checkpoint(
        cls,
        checkpoint: str | os.PathLike | None = None,
        base_config: str | os.PathLike | None = None,
        torch_dtype: torch.dtype | None = None,
        padding: PaddingMode = "seamless",
        **kwargs,
    ) -> "ChordPipeline":
        r"""
        Builds the pipeline from the published `chord_v1.safetensors` (or a file in its layout).

        The modules are built on the meta device and the file's memory-mapped tensors assigned to them, so nothing
        is randomly initialised or copied: in the file's dtype the weights are the mapped tensors themselves, in
        another each tensor is converted once (`chord_pipeline.models.loading_official`). The three prompt
        embeddings are computed once with the checkpoint's text encoder (in float32), stored in the UNet, and the
        text encoder is dropped; they are kept in a small cache file for the next load of the same file
        (`chord_pipeline.models.prompt_cache`; `CHORD_CACHE_DIR=""` turns it off), which then neither converts nor
        runs the text encoder.

        Args:
            checkpoint (`str` or `os.PathLike`, *optional*): A local `.safetensors` file or a hub reference
                `"owner/repo[/file]"`; the official repository `Ubisoft/ubisoft-laforge-chord` by default (gated:
                accept its terms and log in). `HF_HUB_OFFLINE` and the local cache are honoured.
            base_config (`str` or `os.PathLike`, *optional*): A folder with `unet/`, `vae/`, `text_encoder/` configs
                (and optionally a `tokenizer/`); by default the Stable Diffusion 2.1-base configs carried by the
                package.
            torch_dtype (`torch.dtype`, *optional*): Dtype of the pipeline's weights (float32 by default).
            padding (`str`, defaults to `"seamless"`): See the class docstring.
            kwargs: Passed to the pipeline's constructor (`grid_search_view`).
        """
        from ...models import prompt_cache
        from ...models.loading_official import load_official_checkpoint  # transformers only when loading

        unet_config, vae_config, text_config, tokenizer_dir = _read_base_config(base_config)
        path = resolve_checkpoint(checkpoint)
        key = prompt_cache.embeddings_key(path, tokenizer_dir, text_config)

        def embed(text_encoder) -> dict[str, torch.Tensor]:
            embeddings = compute_prompt_embeddings(text_encoder, tokenizer_dir)
            prompt_cache.store_embeddings(key, embeddings)
            return embeddings

        unet, vae = load_official_checkpoint(
            path,
            unet_config,
            vae_config,
            text_config,
            torch_dtype=torch_dtype or torch.float32,
            prompt_embeddings=embed,
            memory_format=torch.channels_last,  # converted with the dtype: set_memory_format below copies nothing
            embeddings=prompt_cache.load_embeddings(key, tuple(TARGET_PROMPTS), PROMPT_LENGTH),
        )
        scheduler = DDIMScheduler.from_config(CHORD_SCHEDULER_CONFIG)
        pipe = cls(unet=unet, vae=vae, scheduler=scheduler, padding=padding, **kwargs)
        pipe.set_memory_format(torch.channels_last)
        pipe.set_fast_upsampling(True)
        logger.info(f"Loaded the Chord checkpoint {path}")
        return pipe


def _check_padding(padding: object) -> str:
    if padding not in PADDING_MODES:
        raise ValueError(f"`padding` must be one of {PADDING_MODES}, got {padding!r}.")
    return padding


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


def _advance(progress) -> None:
    if progress is not None:
        progress.update()


def _tile_offsets(size: int, tile: int, overlap: float, multiple: int, periodic: bool) -> list[int]:
    """Tile starts along one axis: evenly spread, overlapping by about `overlap`, on multiples of `multiple`."""
    if tile >= size:
        return [0]
    step = max(multiple, int(tile * (1.0 - overlap)) // multiple * multiple)
    if periodic:
        count = math.ceil(size / step)
        return sorted({(round(index * size / count) // multiple * multiple) % size for index in range(count)})
    count = math.ceil((size - tile) / step) + 1
    return sorted({round(index * (size - tile) / (count - 1)) // multiple * multiple for index in range(count)})


def _blend_window(height: int, width: int) -> torch.Tensor:
    """Smooth separable weights that fall towards a tile's edges (never to zero, so every pixel is covered)."""

    def ramp(size: int) -> torch.Tensor:
        position = (torch.arange(size, dtype=torch.float32) + 0.5) / size
        return 0.02 + torch.sin(math.pi * position) ** 2

    return ramp(height)[:, None] * ramp(width)[None, :]


def _read_base_config(base_config: str | os.PathLike | None) -> tuple[dict, dict, dict, Path | None]:
    """UNet, VAE and text-encoder configs (and a tokenizer folder, if any) from a folder or the built-in SD 2.1."""
    if base_config is None:
        return dict(SD21_BASE_UNET_CONFIG), dict(SD21_BASE_VAE_CONFIG), dict(SD21_BASE_TEXT_ENCODER_CONFIG), None
    import json

    folder = Path(base_config)
    configs = []
    for component, filename in (("unet", "config.json"), ("vae", "config.json"), ("text_encoder", "config.json")):
        file = folder / component / filename
        if not file.is_file():
            raise ValueError(f"`base_config` must be a folder with {component}/{filename}; {str(file)!r} is missing.")
        config = json.loads(file.read_text())
        configs.append({k: v for k, v in config.items() if not k.startswith("_")})
    tokenizer = folder / "tokenizer"
    return configs[0], configs[1], configs[2], tokenizer if tokenizer.is_dir() else None


def compute_prompt_embeddings(text_encoder, tokenizer_dir: str | os.PathLike | None = None) -> dict[str, torch.Tensor]:
    """The per-target prompt embeddings stored in the UNet (reference section 1): the text encoder's last hidden state
    (after its final layer norm, no attention mask) per target prompt, `[77, dim]` float32 each. Without a tokenizer
    folder, the prompts' ids under SD 2's CLIP tokenizer are used."""
    if tokenizer_dir is not None:
        from transformers import CLIPTokenizer

        tokenizer = CLIPTokenizer.from_pretrained(str(tokenizer_dir))
        ids = {
            name: tokenizer(prompt, padding="max_length", max_length=PROMPT_LENGTH, truncation=True).input_ids
            for name, prompt in TARGET_PROMPTS.items()
        }
    else:
        ids = {
            name: list(tokens) + [SD2_PAD_TOKEN_ID] * (PROMPT_LENGTH - len(tokens))
            for name, tokens in SD2_PROMPT_TOKEN_IDS.items()
        }
    # One pass for the three prompts streams the weights once instead of three times (about 1.4 s instead of
    # 1.7-2.2 s on this project's CPU); each row is computed as alone, up to float32 summation order (<= 5.4e-6).
    with torch.no_grad():
        hidden = text_encoder(torch.tensor(list(ids.values()), device=text_encoder.device)).last_hidden_state
    return {name: state.float() for name, state in zip(ids, hidden, strict=True)}
