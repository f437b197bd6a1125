"""Choosing and loading the models: the estimator (Chord or the classic one) and the SDXL material generator.

This is the product's central decision, made in one place for every front end: `chord estimate`, `chord generate`,
`chord eval` and the app each map their own inputs (options, environment, settings) onto these keyword arguments.

- `load_estimator(choice="auto", ...)` returns a `LoadedEstimator`: the estimator itself (a `MaterialEstimator`),
  its name, why it was chosen, whether its maps tile and the size multiple it needs. `"auto"` takes Chord when
  weights are configured or available to this user (local file, hub cache, or a download), else the classic
  estimator, and says so. Its `estimate` also decides whether each input tiles (`chord_pipeline.materials.tiling`):
  an input that does not is estimated without wrap-around (or made tileable first, when asked), and its material
  says so.
- `load_generator(model, controlnet=..., loras=..., ip_adapter=..., ...)` returns a `ChordMaterialGenerator`.

Environment: `CHORD_CHECKPOINT` names the Chord checkpoint when `checkpoint` is not given; `CHORD_SDXL_MODEL` the SDXL
model when `model` is not given. The hub's own settings (`HF_HUB_OFFLINE`, `HF_TOKEN`, `HF_HOME`) apply.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from .materials import Material
from .materials.tiling import TILEABLE_CHOICES, TilingDecision, check_tileable_setting, decide_tiling
from .models import official_checkpoint
from .models.configs import CHORD_HUB_REPO
from .models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError
from .physics.occlusion import DEFAULT_AMBIENT_OCCLUSION_STRENGTH
from .pipelines.chord.estimation import (
    GRID_SEARCH_VIEWS,
    NON_PERIODIC_PADDING,
    PADDING_MODES,
    MaterialEstimator,
    check_ambient_occlusion_strength,
)
from .pipelines.classic import ClassicChordEstimator
from .pipelines.classic.estimator import MODEL_NAME as CLASSIC_MODEL_NAME
from .pipelines.generation.loaders import load_controlnet, load_ip_adapter
from .utils.devices import choose_device, resolve_dtype
from .utils.hub import (
    CHECKPOINT_ENV,
    DEFAULT_IP_ADAPTER,
    DEFAULT_SDXL_MODEL,
    ESTIMATOR_CHOICES,
    IP_ADAPTER_FILE,
    IP_ADAPTER_SUBFOLDER,
    IP_ADAPTER_WEIGHTS,
    LORA_WEIGHTS,
    SDXL_MODEL_ENV,
    ModelLoadError,
    hub_load_errors,
    hub_load_kwargs,
    missing_weights_message,
)

if TYPE_CHECKING:
    from .pipelines.chord import ChordPipeline
    from .pipelines.generation import ChordMaterialGenerator

__all__ = [
    "CHECKPOINT_ENV",
    "DEFAULT_IP_ADAPTER",
    "DEFAULT_SDXL_MODEL",
    "ESTIMATOR_CHOICES",
    "IP_ADAPTER_SUBFOLDER",
    "IP_ADAPTER_WEIGHTS",
    "SDXL_MODEL_ENV",
    "NON_PERIODIC_PADDING",
    "TILEABLE_CHOICES",
    "EstimatorLoadError",
    "LoadedEstimator",
    "ModelLoadError",
    "classic_estimator",
    "estimation_options",
    "load_controlnet",
    "load_estimator",
    "load_generator",
    "load_ip_adapter",
    "resolve_sdxl_model",
]


class EstimatorLoadError(Exception):
    """The estimator could not be loaded for a reason other than the Chord checkpoint errors (a bad pretrained
    folder, an unreadable file, a failed import)."""


@dataclass
class LoadedEstimator:
    """A loaded estimator and what its outputs record about it.

    Args:
        pipe (`MaterialEstimator`): The estimator: `ChordPipeline` or `ClassicChordEstimator`.
        name (`str`): `"chord"` or `"classic"`.
        why (`str`, *optional*): Why the classic estimator is used (`None` for Chord).
        model (`dict`): What identifies the model in a material's metadata (name, checkpoint or folder, why).
        settings (`dict`): The model's estimation settings recorded with each material (resolution, padding, tiled,
            dtype, device, grid-search view).
        size_multiple (`int`): Processing resolutions must be multiples of this.
        tileable (`bool`): Whether its maps tile (seamless padding / periodic classic steps) when the input does.
        options (`dict`): What `estimate` does around the model, recorded with each material as
            `metadata["options"]` (see `estimation_options`): `tileable`, `make_tileable` and
            `ambient_occlusion_strength`.
    """

    pipe: MaterialEstimator
    name: str
    why: str | None
    model: dict[str, Any]
    settings: dict[str, Any]
    size_multiple: int
    tileable: bool
    options: dict[str, Any] = field(default_factory=lambda: estimation_options())

    @property
    def call_kwargs(self) -> dict[str, Any]:
        """The settings as arguments of the estimator's call (what `estimate` passes, and what
        `ChordMaterialGenerator(estimator_kwargs=...)` takes); `tiled` only when on and `grid_search_view` only for
        Chord (the classic estimator has neither).
        """
        kwargs = {
            "processing_resolution": self.settings["processing_resolution"],
            "ambient_occlusion_strength": self.options["ambient_occlusion_strength"],
        }
        if self.name == "chord":
            kwargs["grid_search_view"] = self.settings["grid_search_view"]
        return {**kwargs, "tiled": True} if self.settings["tiled"] else kwargs

    def tiling_decision(
        self, image: torch.Tensor, tileable: bool | str | None = None, make_tileable: bool | None = None
    ) -> TilingDecision:
        """What `estimate` decides about the tiling of `image` (`decide_tiling` with the `options`, overridden by
        `tileable` and `make_tileable` when given): for a caller that shows the image estimated, to pass back to
        `estimate` as its `decision`."""
        return decide_tiling(
            image,
            self.options["tileable"] if tileable is None else tileable,
            self.options["make_tileable"] if make_tileable is None else make_tileable,
        )

    def estimate(
        self,
        image: torch.Tensor,
        metadata: dict[str, Any],
        tileable: bool | str | None = None,
        make_tileable: bool | None = None,
        decision: TilingDecision | None = None,
        callback_on_step_end: Any | None = None,
    ) -> Material:
        """One `[1, 3, H, W]` image in [0, 1] -> its `Material`, with `metadata` (plus the light it was lit by, the
        `options` and the tiling decision).

        Whether the input tiles is decided first (`chord_pipeline.materials.tiling.decide_tiling`): measured from its
        own seam score (`tileable="auto"`) or as given. One that does not is made tileable first when
        `make_tileable`, else estimated without wrap-around (the classic estimator mirrors its borders, Chord pads
        with `NON_PERIODIC_PADDING` for this call). The material is `tileable` only when its maps really tile: the
        estimator is periodic and the image it estimated tiles. `metadata["tiling"]` records the input's seam
        score, how it was judged, whether it was made tileable and whether the estimate was periodic.

        Args:
            tileable, make_tileable: Override the `options` of the same names for this call (`None`: keep them).
            decision: `tiling_decision(image, tileable, make_tileable)` when the caller has made it already (to
                show the image that was estimated, say), so that it is not made twice; used as it is.
            callback_on_step_end: Called after each of Chord's chain steps (`ChordPipeline.__call__`; the app's
                Cancel raises from it); the classic estimator has no steps and never calls it.
        """
        options = estimation_options(
            self.options["tileable"] if tileable is None else tileable,
            self.options["make_tileable"] if make_tileable is None else make_tileable,
            self.options["ambient_occlusion_strength"],
        )
        if decision is None:
            decision = self.tiling_decision(image, options["tileable"], options["make_tileable"])
        elif not isinstance(decision, TilingDecision):
            raise ValueError(f"`decision` must be a TilingDecision or None, got {type(decision).__name__}.")
        periodic = self.tileable and decision.tiles
        output = self._call(decision.image, periodic, callback_on_step_end)
        metadata = {
            **metadata,
            "light_direction": [float(v) for v in output.light_direction[0].tolist()],
            "options": options,
            "tiling": {**decision.record(), "periodic_estimate": periodic},
        }
        return output.to_materials(tileable=periodic, metadata=metadata)[0]

    def _call(self, image: torch.Tensor, periodic: bool, callback_on_step_end: Any | None = None):
        """The estimator on `image` with `call_kwargs`, without wrap-around unless `periodic`.

        Both estimators take that choice as a per-call argument (`tileable`; Chord then pads with
        `NON_PERIODIC_PADDING` for this call only) and switch nothing shared, so calls from several threads (the app
        running jobs side by side) each keep their own padding without a lock."""
        kwargs = {**self.call_kwargs, "output_type": "pt", "tileable": periodic}
        if callback_on_step_end is not None and self.name == "chord":
            kwargs["callback_on_step_end"] = callback_on_step_end
        return self.pipe(image, **kwargs)


def _check_choice(name: str, value: object, choices: Sequence[object]) -> None:
    if value not in choices:
        raise ValueError(f"`{name}` must be one of {tuple(choices)}, got {value!r}.")


def estimation_options(
    tileable: bool | str = "auto",
    make_tileable: bool = False,
    ambient_occlusion_strength: float = DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
) -> dict[str, Any]:
    """The `LoadedEstimator.options`, checked (a `ValueError` names a bad one): see `load_estimator`."""
    check_tileable_setting(tileable)
    if not isinstance(make_tileable, bool):
        raise ValueError(f"`make_tileable` must be a bool, got {make_tileable!r}.")
    return {
        "tileable": tileable,
        "make_tileable": make_tileable,
        "ambient_occlusion_strength": check_ambient_occlusion_strength(ambient_occlusion_strength),
    }


def _settings(
    processing_resolution: int, padding: str, tiled: bool, dtype: torch.dtype, device: torch.device, view: str
) -> dict[str, Any]:
    return {
        "processing_resolution": processing_resolution,
        "padding": padding,
        "tiled": tiled,
        "dtype": str(dtype).removeprefix("torch."),
        "device": str(device),
        "grid_search_view": view,
    }


def classic_estimator(
    why: str,
    padding: str | None = None,
    processing_resolution: int = 1024,
    grid_search_view: str | None = None,
    tileable: bool | str = "auto",
    make_tileable: bool = False,
    ambient_occlusion_strength: float = DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
) -> LoadedEstimator:
    """The classic estimator (no weights, CPU), with the reason it is used recorded for the output.

    Args:
        why: Shown to the user and recorded in each material's metadata (e.g. `"--estimator classic"`).
        padding: `"seamless"` (default: periodic steps, maps tile) or another of `PADDING_MODES` (mirrored borders).
        processing_resolution: Longer edge the estimate runs at (0: native size).
        grid_search_view: Camera of the roughness/metalness grid search (default: perspective).
        tileable, make_tileable, ambient_occlusion_strength: As `load_estimator`.
    """
    if padding is not None:
        _check_choice("padding", padding, PADDING_MODES)
    view = grid_search_view or "perspective"
    _check_choice("grid_search_view", view, GRID_SEARCH_VIEWS)
    options = estimation_options(tileable, make_tileable, ambient_occlusion_strength)
    periodic = (padding or "seamless") == "seamless"
    settings = _settings(
        processing_resolution, "periodic" if periodic else "mirror", False, torch.float32, torch.device("cpu"), view
    )
    return LoadedEstimator(
        pipe=ClassicChordEstimator(tileable=periodic),
        name="classic",
        why=why,
        model={"name": "classic", "description": CLASSIC_MODEL_NAME, "why": why},
        settings=settings,
        size_multiple=1,
        tileable=periodic,
        options=options,
    )


def load_estimator(
    choice: str = "auto",
    checkpoint: str | os.PathLike | None = None,
    pretrained: str | os.PathLike | None = None,
    base_config: str | os.PathLike | None = None,
    padding: str | None = None,
    device: str | torch.device = "auto",
    dtype: str | torch.dtype = "auto",
    processing_resolution: int = 1024,
    tiled: bool = False,
    grid_search_view: str | None = None,
    choice_label: str = "choice='classic'",
    tileable: bool | str = "auto",
    make_tileable: bool = False,
    ambient_occlusion_strength: float = DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
) -> LoadedEstimator:
    """Chooses and loads the estimator.

    Args:
        choice: `"chord"` (the Chord model; its weights are needed), `"classic"` (the analytic estimator) or `"auto"`
            (Chord when a checkpoint or folder is given, `CHORD_CHECKPOINT` is set, or the official weights are in
            the hub cache or downloadable for this user; else classic, with the reason).
        checkpoint: A local `.safetensors` file or a hub reference `owner/repo[/file]` (default: `CHORD_CHECKPOINT`,
            else the official gated repository).
        pretrained: A folder written by `ChordPipeline.save_pretrained` (instead of `checkpoint`).
        base_config: Folder of unet/vae/text_encoder configs for `checkpoint` (default: SD 2.1, shipped).
        padding: One of `PADDING_MODES` (default: `"seamless"`; a `pretrained` folder's own setting).
        device, dtype: `"auto"` or a device / dtype (auto: CUDA, MPS, else CPU; bfloat16 where it is native).
        processing_resolution, tiled, grid_search_view: The estimation settings (as `ChordPipeline.__call__`).
        choice_label: How the caller names an explicit `choice="classic"` in the recorded reason (the CLI says
            `"--estimator classic"`, the app `"CHORD_ESTIMATOR=classic"`).
        tileable: Whether inputs tile: `"auto"` (measure each input's own seam score; one that does not tile is
            estimated without wrap-around and its material is not tileable), `True` or `False` (for every input).
        make_tileable: Make an input that does not tile tileable first
            (`chord_pipeline.materials.tiling.make_tileable`) instead of estimating it as it is.
        ambient_occlusion_strength: Strength of the ambient occlusion computed from the height (0: no AO map).
            These three are the estimator's `options`, recorded with each material as `metadata["options"]`.

    Raises:
        ValueError: An argument is invalid (the message names it).
        ChordWeightsNotFoundError: The checkpoint cannot be found or downloaded (the message says how to get it).
        ChordCheckpointError: The file is not a Chord checkpoint.
        EstimatorLoadError: Anything else that prevents loading (a bad `pretrained` folder, an unreadable file).
    """
    _check_choice("choice", choice, ESTIMATOR_CHOICES)
    if padding is not None:
        _check_choice("padding", padding, PADDING_MODES)
    if grid_search_view is not None:
        _check_choice("grid_search_view", grid_search_view, GRID_SEARCH_VIEWS)
    options = estimation_options(tileable, make_tileable, ambient_occlusion_strength)
    if checkpoint is not None and pretrained is not None:
        raise ValueError("`checkpoint` and `pretrained` cannot be combined: give one source of weights.")
    if pretrained is not None and base_config is not None:
        raise ValueError("`base_config` applies to `checkpoint`; a `pretrained` folder carries its own configs.")
    if choice == "classic":
        return classic_estimator(choice_label, padding, processing_resolution, grid_search_view, **options)
    reference = checkpoint or os.environ.get(CHECKPOINT_ENV) or None
    if choice == "auto" and pretrained is None and reference is None:
        # Nothing named: the official weights if the hub (or its cache) has them for this user, else the classic
        # estimator, and the output says which and why.
        try:
            official_checkpoint.resolve_checkpoint(None)
        except ChordWeightsNotFoundError as err:
            why = f"no Chord weights are configured or available ({err})"
            return classic_estimator(why, padding, processing_resolution, grid_search_view, **options)
    device = choose_device(device) if isinstance(device, str) else device
    dtype = resolve_dtype(dtype, device) if isinstance(dtype, str) else dtype
    pipe, model = _load_chord(reference, pretrained, base_config, padding, dtype)
    pipe = pipe.to(device)
    pipe.set_progress_bar_config(disable=True)
    view = grid_search_view or pipe.config.grid_search_view
    return LoadedEstimator(
        pipe=pipe,
        name="chord",
        why=None,
        model=model,
        settings=_settings(processing_resolution, pipe.config.padding, tiled, dtype, device, view),
        size_multiple=pipe.size_multiple,
        tileable=pipe.config.padding == "seamless",
        options=options,
    )


def _load_chord(
    reference: str | os.PathLike | None,
    pretrained: str | os.PathLike | None,
    base_config: str | os.PathLike | None,
    padding: str | None,
    dtype: torch.dtype,
) -> tuple[ChordPipeline, dict[str, Any]]:
    """The Chord pipeline from a pretrained folder or a checkpoint, and its metadata record."""
    # Imported here, not at the top: the pipeline imports diffusers and transformers (seconds), which the classic
    # estimator needs neither of, so `chord estimate --estimator classic` (or `auto` without weights) starts fast.
    from .pipelines.chord import ChordPipeline

    try:
        if pretrained is not None:
            folder = Path(pretrained).expanduser()
            if not (folder / "model_index.json").is_file():
                raise EstimatorLoadError(
                    f"`pretrained` {str(folder)!r} is not a folder written by ChordPipeline.save_pretrained "
                    "(it has no model_index.json)."
                )
            pipe = ChordPipeline.from_pretrained(str(folder), torch_dtype=dtype)
            if padding is not None:
                pipe.set_padding(padding)
            return pipe, {"name": "chord", "pretrained": str(folder.resolve())}
        # Before the model is built: a missing file fails fast.
        path = official_checkpoint.resolve_checkpoint(reference)
        pipe = ChordPipeline.from_official_checkpoint(
            path, base_config=base_config, torch_dtype=dtype, padding=padding or "seamless"
        )
        local = Path(reference).expanduser() if reference else None
        shown = str(local.resolve()) if local is not None and local.is_file() else (str(reference or CHORD_HUB_REPO))
        model = {"name": "chord", "checkpoint": shown}
        if base_config is not None:
            model["base_config"] = str(Path(base_config).resolve())
        return pipe, model
    except (ChordWeightsNotFoundError, ChordCheckpointError, EstimatorLoadError):
        raise
    except Exception as err:  # a folder diffusers cannot read, a corrupt file, a failed import
        raise EstimatorLoadError(f"Could not load the Chord model: {type(err).__name__}: {err}") from err


def resolve_sdxl_model(model: str | None = None) -> str:
    """The SDXL model to load: `model`, else `CHORD_SDXL_MODEL`, else SDXL base 1.0."""
    return model or os.environ.get(SDXL_MODEL_ENV) or DEFAULT_SDXL_MODEL


def _lora_kwargs(lora: str) -> dict[str, Any]:
    """`hub_load_kwargs` for a LoRA; one read from the cache only is named by its file (found there), since diffusers
    cannot list a repository's files offline."""
    how = hub_load_kwargs("the LoRA", lora, LORA_WEIGHTS, "lora")
    return {**how, "weight_name": LORA_WEIGHTS} if how else how


def load_generator(
    model: str | None = None,
    estimator: MaterialEstimator | None = None,
    controlnet: str | None = None,
    loras: Sequence[str] = (),
    lora_scale: float = 1.0,
    ip_adapter: str | None = None,
    variant: str | None = "auto",
    device: str | torch.device = "auto",
    dtype: str | torch.dtype = "auto",
    progress_bar: bool = True,
) -> ChordMaterialGenerator:
    """Loads SDXL as a `ChordMaterialGenerator`, with the ControlNet, LoRAs and IP-Adapter asked for.

    Args:
        model: Hub id or local folder of an SDXL text-to-image model (default: `resolve_sdxl_model()`).
        estimator: The estimator that turns generated textures into materials (default: the classic one).
        controlnet: Hub id or folder of an SDXL ControlNet.
        loras: LoRA weights (hub ids, folders or files), fused into the UNet at `lora_scale` (needs peft).
        ip_adapter: Hub repository of the SDXL IP-Adapter to load (e.g. `DEFAULT_IP_ADAPTER`), or `None`.
        variant: Weight variant; `"auto"` takes `"fp16"` for SDXL base and the default for other models.
        device, dtype: `"auto"` or a device / dtype.
        progress_bar: Show the diffusers progress bars.

    Every model is checked before any is loaded (`chord_pipeline.utils.hub.hub_load_kwargs`: the local cache, then
    one hub probe bounded by about a second): one that is neither local nor downloadable fails at once, naming it,
    instead of sitting in the hub's retries or after gigabytes of the others were read; cached ones load from the
    cache when the hub does not answer.

    Raises:
        ModelLoadError: A model could not be loaded; the message says why and how to get it.
    """
    model = resolve_sdxl_model(model)
    device = choose_device(device) if isinstance(device, str) else device
    dtype = resolve_dtype(dtype, device) if isinstance(dtype, str) else dtype
    if variant == "auto":
        variant = "fp16" if model == DEFAULT_SDXL_MODEL else None
    elif variant is not None and variant.lower() == "none":
        variant = None
    if loras and importlib.util.find_spec("peft") is None:
        raise ModelLoadError("LoRAs need the peft package (pip install peft).")
    how = hub_load_kwargs("the SDXL model", model, "model_index.json", "sdxl")
    lora_how = [_lora_kwargs(lora) for lora in loras]
    if controlnet:
        hub_load_kwargs("the ControlNet", controlnet, "config.json", "controlnet")
    if ip_adapter is not None:
        hub_load_kwargs("the IP-Adapter", ip_adapter, IP_ADAPTER_FILE, "ip_adapter")
    # Imported here: SDXL's pipelines import diffusers and transformers (seconds), which estimating needs neither of.
    from .pipelines.generation import ChordMaterialGenerator

    controlnet_model = load_controlnet(controlnet, dtype=dtype) if controlnet else None
    errors = hub_load_errors()
    try:
        extra = {"variant": variant, **how} if variant else how
        generator = ChordMaterialGenerator.from_pretrained(
            model, estimator=estimator, controlnet=controlnet_model, torch_dtype=dtype, **extra
        )
    except errors as err:
        raise ModelLoadError(missing_weights_message("the SDXL model", model, "sdxl", err)) from err
    base = generator.base
    if loras:
        names = []
        for index, (lora, lora_kwargs) in enumerate(zip(loras, lora_how, strict=True)):
            name = f"lora_{index}"
            try:
                base.load_lora_weights(lora, adapter_name=name, **lora_kwargs)
            except errors as err:
                raise ModelLoadError(missing_weights_message("the LoRA", lora, "lora", err)) from err
            names.append(name)
        base.fuse_lora(adapter_names=names, lora_scale=lora_scale)
        base.unload_lora_weights()  # the fused weights stay; the LoRA layers go
    if ip_adapter is not None:
        load_ip_adapter(base, ip_adapter)
    base.to(device)
    if controlnet_model is not None:
        generator.controlnet = controlnet_model.to(device)
    generator.set_progress_bar_config(disable=not progress_bar, leave=False)
    return generator
