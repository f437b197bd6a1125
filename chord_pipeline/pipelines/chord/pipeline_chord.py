"""ChordPipeline: PBR material estimation from a texture image with a chain of single-step diffusion predictions."""

import contextvars
import itertools
import math
import os
from collections.abc import Callable

import torch
from diffusers import AutoencoderKL, DDIMScheduler, DiffusionPipeline
from diffusers.utils import logging, replace_example_docstring

from ...maps import CHAIN_STEPS, TARGET_PROMPTS, TARGETS
from ...models.configs import CHORD_SCHEDULER_CONFIG, PROMPT_LENGTH
from ...models.lego_unet import LegoUNet2DConditionModel
from ...models.official_checkpoint import resolve_checkpoint
from ...models.seamless import padding_scope, set_conv_padding
from ...models.upsampling import set_fast_upsampling
from ...physics.irradiance import approximate_irradiance
from ...physics.lighting import estimate_light_direction
from ...physics.occlusion import DEFAULT_AMBIENT_OCCLUSION_STRENGTH
from ...utils.validation import check_int, check_number
from .chain import decode_latent, encode_image, run_chord_chain, single_step_latent

# What both estimators share lives in `estimation` (no diffusers there, so the classic estimator starts fast).
from .estimation import (
    DEFAULT_PROCESSING_RESOLUTION,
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
from .tiling import blend_window, tile_offsets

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
        default_processing_resolution (`int`, defaults to 1024): The processing resolution of a call that gives
            none (Chord v1 was trained at 1024); 0: native.
    """

    model_cpu_offload_seq = "unet->vae"

    def __init__(
        self,
        unet: LegoUNet2DConditionModel,
        vae: AutoencoderKL,
        scheduler: DDIMScheduler,
        padding: str = "seamless",
        grid_search_view: str = "perspective",
        default_processing_resolution: int = DEFAULT_PROCESSING_RESOLUTION,
    ):
        super().__init__()
        check_int("default_processing_resolution", default_processing_resolution, 0)
        self.register_modules(unet=unet, vae=vae, scheduler=scheduler)
        self.register_to_config(
            padding=padding,
            grid_search_view=grid_search_view,
            default_processing_resolution=default_processing_resolution,
        )
        self.image_processor = ChordImageProcessor()
        self.set_padding(padding)
        # The fast paths, here so that a pipeline is the same however it is built (constructor, `from_pretrained`,
        # `from_official_checkpoint`): both change float rounding only, and keep the modules trainable.
        self.set_memory_format(torch.channels_last)
        self.set_fast_upsampling(True)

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

        `torch.channels_last` (what every pipeline starts with) is the layout oneDNN and cuDNN convolve fastest, and
        it carries through the chain: each convolution's output keeps its weight's layout, and the periodic padding
        keeps its input's (`chord_pipeline.models.seamless.periodic_pad`); README, Performance, has the figures.
        Results differ from `torch.contiguous_format` by float rounding only. The parameters stay the same objects
        (an optimizer holding them is unaffected).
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
        for 16/36 of the multiply-adds, float rounding aside, with gradients to the original 3x3 weights. Every
        pipeline starts with it on; `enabled=False` restores the original computation."""
        for module in (self.unet, self.vae):
            set_fast_upsampling(module, enabled)

    def compile_networks(self, **compile_kwargs) -> None:
        """Compiles the UNet and the VAE's encoder and decoder with `torch.compile`, in place (`nn.Module.compile`:
        the modules, their names and state dicts stay as they are).

        Worth it for many calls at one size (a batch of textures on a GPU): each new image size, padding mode and
        each of the chain's three targets compiles once, and the first call pays for all of them. On a CPU the
        convolutions are oneDNN's either way, so compiling is not expected to repay its time for a few images
        (README, Performance, has the measured compile times). Results differ from eager by float rounding only.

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
            if progress is not None:
                progress.update()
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
        check_int("batch_size", batch_size, 1, expected="a positive integer")
        check_number("tile_overlap", tile_overlap, 0.0, 0.9, exclusive_maximum=True, expected="a fraction in [0, 0.9)")

    @torch.no_grad()
    @replace_example_docstring(EXAMPLE_DOC_STRING)
    def __call__(
        self,
        image: PipelineImageInput,
        processing_resolution: int | None = None,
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
            processing_resolution (`int`, *optional*): Longer edge the chain runs at (a multiple of the networks'
                stride); `None`: the config's `default_processing_resolution` (1024, the resolution Chord was trained
                at); `0`: the native resolution (a tileable input resampled periodically to the nearest multiples of
                the stride, others padded; both brought back). Outputs always come back at the input's size.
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
            processing_resolution = self.config.default_processing_resolution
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
        plans = [tile_offsets(edge, min(tile, edge), tile_overlap, multiple, periodic) for edge in work_size]
        window = blend_window(min(tile, work_size[0]), min(tile, work_size[1]))  # [th,tw]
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
        from ...models.loading_official import (  # transformers only when loading
            compute_prompt_embeddings,
            load_official_checkpoint,
            read_base_config,
        )

        unet_config, vae_config, text_config, tokenizer_dir = read_base_config(base_config)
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
            memory_format=torch.channels_last,  # converted with the dtype: the constructor's layout copies nothing
            embeddings=prompt_cache.load_embeddings(key, tuple(TARGET_PROMPTS), PROMPT_LENGTH),
        )
        scheduler = DDIMScheduler.from_config(CHORD_SCHEDULER_CONFIG)
        pipe = cls(unet=unet, vae=vae, scheduler=scheduler, padding=padding, **kwargs)
        logger.info(f"Loaded the Chord checkpoint {path}")
        return pipe


def _check_padding(padding: object) -> str:
    if padding not in PADDING_MODES:
        raise ValueError(f"`padding` must be one of {PADDING_MODES}, got {padding!r}.")
    return padding
