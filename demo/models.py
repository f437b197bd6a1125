"""One model manager for the whole app: pipelines load lazily, on first use, once, and share their weights.

- The estimator is Chord (`ChordPipeline`) when its weights are configured or available, else the classic
  estimator, labelled as the offline default. Loading goes through the CLI's own loader, so the app and
  `chord estimate` pick the same model for the same settings.
- SDXL is loaded once; img2img, inpainting and ControlNet pipelines derive from it with `from_pipe` (inside
  `ChordMaterialGenerator`), and ControlNets are loaded once per kind and swapped in.
- Whether each model is available is decided once, quickly (`availability`: the local cache, `HF_HUB_OFFLINE`,
  `CHORD_ALLOW_DOWNLOADS`, and one hub probe bounded by about a second, `chord_pipeline.utils.hub`), and
  remembered until `recheck`. Tabs preselect the backend that works from it, and no request ever waits on hub
  retries: an unreachable hub reads as "unavailable", with the reason.
- Nothing is downloaded when downloads are off (`CHORD_ALLOW_DOWNLOADS=0` or `HF_HUB_OFFLINE=1`): the tab explains
  what is missing and how to get it.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any, NamedTuple

import torch

from chord_pipeline.loading import (
    EstimatorLoadError,
    LoadedEstimator,
    classic_estimator,
    load_controlnet,
    load_estimator,
    load_generator,
)
from chord_pipeline.models.configs import CHORD_CHECKPOINT_FILENAME, CHORD_HUB_REPO
from chord_pipeline.models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError
from chord_pipeline.utils.devices import choose_device, resolve_dtype
from chord_pipeline.utils.hub import (
    DOWNLOAD_SIZES,
    IP_ADAPTER_SUBFOLDER,
    IP_ADAPTER_WEIGHTS,
    Availability,
    ModelLoadError,
    hub_reachable,
    model_availability,
    unavailable_help,
)

from .settings import Settings

logger = logging.getLogger(__name__)
CLASSIC_CHOSEN = "CHORD_ESTIMATOR=classic"  # why the classic estimator runs when the settings chose it


class ModelUnavailable(RuntimeError):
    """A model a tab needs is not available; the message says what it is and how to get it."""


class ModelSource(NamedTuple):
    """Where one of the app's models comes from, and how a user names another."""

    reference: str  # hub id, `owner/repo/file` or local path
    filename: str  # a file its repository holds (what the cache is asked for)
    what: str  # how messages name it
    size_key: str | None  # its entry in `DOWNLOAD_SIZES`
    setting: str  # the environment variable that points elsewhere


class ModelManager:
    """Loads and holds the app's models.

    Args:
        settings: Model ids, device, dtype and whether downloads are allowed.
        estimator: A ready `chord_pipeline.loading.LoadedEstimator` to use instead of loading one (tests, notebooks).
        generator: A ready `ChordMaterialGenerator` to use instead of loading SDXL (tests: tiny components).
        controlnets: Ready ControlNet models by kind (`"edges"`, `"lineart"`, `"depth"`), same purpose.
    """

    def __init__(
        self,
        settings: Settings,
        estimator: LoadedEstimator | None = None,
        generator: Any | None = None,
        controlnets: dict[str, Any] | None = None,
    ):
        self.settings = settings
        self._estimator = estimator
        self._generator = generator
        self._controlnets: dict[str, Any] = dict(controlnets or {})
        self._ip_adapter_loaded = False
        self._availability: dict[str, Availability] = {}
        self._lock = threading.RLock()
        self._device = None
        self._dtype = None

    # --- devices ------------------------------------------------------------------------------------------------

    @property
    def device(self):
        if self._device is None:
            self._device = choose_device(self.settings.device)
        return self._device

    @property
    def dtype(self):
        if self._dtype is None:
            self._dtype = resolve_dtype(self.settings.dtype, self.device)
        return self._dtype

    @property
    def generation_size(self) -> int:
        """The side of generated textures: `CHORD_GENERATION_SIZE`, else SDXL's 1024 on an accelerator and 512 on a
        CPU (a quarter of the work)."""
        if self.settings.generation_size:
            return self.settings.generation_size
        return 1024 if self.device.type != "cpu" else 512

    def size_note(self, sdxl: bool = True) -> str:
        """Why results of the generation tabs have the size they have, for their notes; `sdxl=False` for an offline
        result (made at the same size, without SDXL's reason for it)."""
        size = self.generation_size
        if self.settings.generation_size:
            return f"{size}x{size} (this server's setting)"
        if size == 512:
            if not sdxl:
                return "512x512 (the generation tabs' size on a CPU)"
            return "512x512 (on a CPU: SDXL's 1024 px would take four times the work)"
        return f"{size}x{size}"

    # --- availability -------------------------------------------------------------------------------------------

    def _source(self, model: str) -> ModelSource:
        """Where `model` (`"chord"`, `"sdxl"`, `"ip_adapter"` or `"controlnet:<kind>"`) comes from."""
        settings = self.settings
        if model == "chord":
            reference = settings.checkpoint or CHORD_HUB_REPO
            return ModelSource(reference, CHORD_CHECKPOINT_FILENAME, "The Chord checkpoint", None, "CHORD_CHECKPOINT")
        if model == "sdxl":
            return ModelSource(settings.sdxl_model, "model_index.json", "The SDXL model", "sdxl", "CHORD_SDXL_MODEL")
        if model == "ip_adapter":
            weights = f"{IP_ADAPTER_SUBFOLDER}/{IP_ADAPTER_WEIGHTS}"
            return ModelSource(settings.ip_adapter, weights, "The IP-Adapter", "ip_adapter", "CHORD_IP_ADAPTER")
        kind = model.removeprefix("controlnet:")
        if not model.startswith("controlnet:") or kind not in settings.controlnets:
            raise ValueError(
                "`model` must be 'chord', 'sdxl', 'ip_adapter' or 'controlnet:<kind>' with a kind in "
                f"{tuple(settings.controlnets)}, got {model!r}."
            )
        setting = f"CHORD_CONTROLNET_{kind.upper()}"
        return ModelSource(settings.controlnets[kind], "config.json", f"The {kind} ControlNet", "controlnet", setting)

    def availability(self, model: str) -> Availability:
        """Whether `model` (`"chord"`, `"sdxl"`, `"ip_adapter"`, `"controlnet:<kind>"`) is local, downloadable or
        unavailable, decided on first ask and remembered (`recheck` asks again). Never loads or downloads."""
        with self._lock:
            if model not in self._availability:
                self._availability[model] = self._decide(model)
            return self._availability[model]

    def _decide(self, model: str) -> Availability:
        loaded = (
            (model == "chord" and self._estimator is not None and self._estimator.name == "chord")
            or (model == "sdxl" and self._generator is not None)
            or (model.startswith("controlnet:") and model.split(":", 1)[1] in self._controlnets)
        )
        if loaded:
            return Availability("local", "loaded")
        if model == "chord" and self.settings.estimator == "classic":
            return Availability("unavailable", CLASSIC_CHOSEN)
        source = self._source(model)
        return model_availability(source.reference, source.filename, allow_downloads=self.settings.allow_downloads)

    def recheck(self) -> str:
        """Forgets the remembered availability and probes the hub again; returns the new `status_markdown`."""
        with self._lock:
            self._availability.clear()
            if self.settings.allow_downloads:
                hub_reachable(refresh=True)
        return self.status_markdown()

    def unavailable_message(self, model: str) -> str:
        """Why `model` cannot be used here and how to enable it (one paragraph for a tab or an error)."""
        source = self._source(model)
        help_text = unavailable_help(source.what, source.reference, source.size_key, source.setting)
        return f"{help_text} (Here: {self.availability(model).reason}.)"

    def status_markdown(self) -> str:
        """A short list of the app's models and where each stands, for the header's model panel, with how to add each
        one that cannot be used here (the environment variables: the one place the app states them)."""
        models = [("chord", "Chord weights"), ("sdxl", "SDXL"), ("ip_adapter", "IP-Adapter")]
        models += [(f"controlnet:{kind}", f"{kind} ControlNet") for kind in self.settings.controlnets]
        lines = []
        for model, label in models:
            found = self.availability(model)
            lines.append(f"- **{label}**: {found.state} ({found.reason}).")
            if not found.usable:  # how to add it (for the reason it is missing here): said here only
                source = self._source(model)
                what = (source.what, source.reference, source.size_key, source.setting)
                lines.append(f"  {unavailable_help(*what, found.hint)}")
        return "\n".join(lines)

    def preload(self) -> None:
        """Loads every model that is available now, on the accelerator (what ZeroGPU needs: models are moved to
        `"cuda"` when the app starts, outside the GPU jobs). A model that fails to load is reported in the log and
        left to the tab's own message."""
        if self.settings.device == "auto":
            self._device = torch.device("cuda")  # ZeroGPU defers the move until a job holds a GPU
        try:
            self.estimator()
            if self.generation_ready():
                self.generator()
        except (ModelUnavailable, EstimatorLoadError, OSError, RuntimeError) as err:
            logger.warning("preloading the models failed: %s", err)

    # --- the estimator --------------------------------------------------------------------------------------------

    def chord_weights_available(self) -> bool:
        """Whether Chord's weights are local (configured file or hub cache), without loading or downloading."""
        return self.availability("chord").state == "local"

    def estimator(self) -> LoadedEstimator:
        """The estimator, loaded on first call (Chord when possible, else classic; `Estimator.model` says which)."""
        with self._lock:
            if self._estimator is None:
                self._estimator = self._load_estimator()
            return self._estimator

    def _load_estimator(self) -> LoadedEstimator:
        settings = self.settings
        choice = settings.estimator

        def classic(why: str) -> LoadedEstimator:
            return classic_estimator(why, processing_resolution=settings.processing_resolution)

        if choice == "classic":
            return classic(CLASSIC_CHOSEN)
        found = self.availability("chord")
        if not found.usable:
            if choice == "chord":
                raise ModelUnavailable(self.unavailable_message("chord"))
            return classic(f"no Chord weights: {found.reason}")
        try:
            estimator = load_estimator(
                choice=choice,
                checkpoint=settings.checkpoint,
                device=self.device,
                dtype=self.dtype,
                processing_resolution=settings.processing_resolution,
                choice_label=CLASSIC_CHOSEN,
            )
        except (ChordWeightsNotFoundError, ChordCheckpointError) as err:
            if choice == "chord":
                raise ModelUnavailable(str(err)) from err
            return classic(f"the Chord weights could not be loaded ({err})")
        if estimator.name == "chord":
            estimator.pipe.set_progress_bar_config(disable=False, desc="Chord chain")  # shown in the UI
        return estimator

    def estimator_label(self) -> str:
        """One short line for the UI: which estimator runs (or will run) and why."""
        loaded = self._estimator
        if loaded is not None:  # the same line once loaded: the reason stays
            return _classic_label(loaded.why) if loaded.name == "classic" else describe_estimator(loaded)
        if self.settings.estimator == "classic":
            return _classic_label(CLASSIC_CHOSEN)
        found = self.availability("chord")
        if found.state == "local":
            return "Chord (weights found; loaded on first use)."
        if found.usable:
            return "Chord, its weights downloaded on first use (else the classic estimator)."
        return _classic_label(f"no Chord weights: {found.reason}")

    # --- SDXL -------------------------------------------------------------------------------------------------------

    def sdxl_available(self) -> bool:
        """Whether SDXL is loaded or local (no download needed)."""
        return self.availability("sdxl").state == "local"

    def generation_ready(self, controlnet: str | None = None) -> bool:
        """Whether the SDXL backend (with the ControlNet of kind `controlnet`) can run: local, or downloadable."""
        models = ["sdxl"] + ([f"controlnet:{controlnet}"] if controlnet else [])
        return all(self.availability(model).usable for model in models)

    def generation_label(self, controlnet: str | None = None) -> str:
        """One line for a generation tab: what SDXL (and the ControlNet) will be, or why it cannot run here."""
        models = ["sdxl"] + ([f"controlnet:{controlnet}"] if controlnet else [])
        missing = [model for model in models if not self.availability(model).usable]
        if missing:
            if "sdxl" not in missing:
                what = f"The {controlnet} ControlNet is"
            else:
                what = "SDXL is" if len(missing) == 1 else f"SDXL and its {controlnet} ControlNet are"
            return (
                f"{what} not available on this server, so this tab runs its offline path (no weights); "
                "*Models on this server*, above, says how to add it."
            )
        if any(self.availability(model).state == "downloadable" for model in models):
            return (
                f"SDXL `{self.settings.sdxl_model}` is downloaded on first use ({DOWNLOAD_SIZES['sdxl']}); that "
                "takes a while once."
            )
        return f"SDXL `{self.settings.sdxl_model}` (loaded on first use)."

    def generator(self, controlnet: str | None = None, ip_adapter: bool = False) -> Any:
        """The material generator, with the ControlNet of kind `controlnet` loaded and/or the IP-Adapter loaded.

        One generator serves every tab and request. A request passes its ControlNet to the call
        (`controlnet=models.controlnet(kind)`): the generator's default ControlNet (the first one loaded) is never
        swapped under another request. The IP-Adapter stays loaded; requests without a reference image are not
        affected by it (`ChordMaterialGenerator`).

        Raises:
            ModelUnavailable: SDXL (or the ControlNet / IP-Adapter) is not available; the message says how to get it.
        """
        with self._lock:
            if self._generator is None:
                if not self.availability("sdxl").usable:
                    raise ModelUnavailable(self.unavailable_message("sdxl"))
                try:
                    self._generator = load_generator(
                        self.settings.sdxl_model, estimator=self.estimator().pipe, device=self.device, dtype=self.dtype
                    )
                except ModelLoadError as err:
                    raise ModelUnavailable(str(err)) from err
            generator = self._generator
            if controlnet is not None:
                model = self.controlnet(controlnet)
                if generator.controlnet is None:
                    generator.controlnet = model
            if ip_adapter:
                self._load_ip_adapter(generator)
            return generator

    def controlnet(self, kind: str) -> Any:
        """The ControlNet of kind `kind`, loaded on first use (raises `ModelUnavailable`)."""
        with self._lock:
            return self._controlnet(kind)

    def _controlnet(self, kind: str) -> Any:
        if kind not in self.settings.controlnets:
            raise ValueError(f"`controlnet` must be one of {tuple(self.settings.controlnets)}, got {kind!r}.")
        if kind not in self._controlnets:
            if not self.availability(f"controlnet:{kind}").usable:
                raise ModelUnavailable(self.unavailable_message(f"controlnet:{kind}"))
            try:
                model = load_controlnet(self.settings.controlnets[kind], dtype=self.dtype)
            except ModelLoadError as err:
                raise ModelUnavailable(
                    self.unavailable_message(f"controlnet:{kind}") + f" (cause: {err.__cause__ or err})"
                ) from err
            self._controlnets[kind] = model.to(self.device)
        return self._controlnets[kind]

    def _load_ip_adapter(self, generator: Any) -> None:
        if self._ip_adapter_loaded or getattr(generator.base, "image_encoder", None) is not None:
            self._ip_adapter_loaded = True
            return
        if not self.availability("ip_adapter").usable:
            raise ModelUnavailable(self.unavailable_message("ip_adapter"))
        try:
            generator.load_ip_adapter(self.settings.ip_adapter, device=self.device)
        except ModelLoadError as err:
            cause = f" (cause: {err.__cause__ or err})"
            raise ModelUnavailable(self.unavailable_message("ip_adapter") + cause) from err
        self._ip_adapter_loaded = True


def _classic_label(why: str | None) -> str:
    """The estimator line of the classic estimator, chosen by the settings or for want of Chord (`why`)."""
    if why == CLASSIC_CHOSEN:
        return f"Classic estimator ({CLASSIC_CHOSEN})."
    return f"Classic estimator, the offline default (no weights): {why}."


def describe_estimator(estimator: LoadedEstimator) -> str:
    """The estimator in one short line, as the UI shows it with results (`estimator_details` says more)."""
    model = estimator.model
    if model.get("name") == "classic":
        return "Classic estimator, the offline default (no weights)."
    source = model.get("checkpoint") or model.get("pretrained") or "Chord"
    return f"Chord (`{Path(source).name if Path(source).is_absolute() else source}`)."


def estimator_details(estimator: LoadedEstimator) -> str:
    """Why this estimator runs, and what that means for the maps (for a disclosure under the result)."""
    model = estimator.model
    if model.get("name") == "classic":
        return (
            f"Chose the classic estimator: {model.get('why', '')}. It is an analytic estimate (no network): its maps "
            "are a usable start, not Chord's quality (*What the classic estimator's maps are good for*, in the "
            "Estimate tab, says more; the adjust panel below corrects them). Chord needs its weights: *Models on this "
            "server*, at the top, says how to add them."
        )
    return f"Chord's chain of single-step predictions, settings {estimator.settings}."
