"""One model manager for the whole app: pipelines load lazily, on first use, once, and share their weights.

- The estimator is Chord (`ChordPipeline`) when its weights are configured or available, else the classic
  estimator, labelled as the offline default. Loading goes through the CLI's own loader, so the app and
  `chord estimate` pick the same model for the same settings.
- SDXL is loaded once; img2img, inpainting and ControlNet pipelines derive from it with `from_pipe` (inside
  `ChordMaterialGenerator`), and ControlNets are loaded once per kind and swapped in.
- Nothing touches the network before a tab needs a model, and nothing is downloaded when downloads are off
  (`CHORD_ALLOW_DOWNLOADS=0` or `HF_HUB_OFFLINE=1`): the tab explains what is missing and how to get it.
"""

from __future__ import annotations

import threading
from typing import Any

from chord_pipeline.loading import (
    LoadedEstimator,
    classic_estimator,
    load_controlnet,
    load_estimator,
    load_generator,
    load_ip_adapter,
)
from chord_pipeline.models.configs import CHORD_CHECKPOINT_FILENAME, CHORD_HUB_REPO
from chord_pipeline.models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError
from chord_pipeline.utils.devices import choose_device, resolve_dtype
from chord_pipeline.utils.hub import (
    DOWNLOAD_SIZES,
    IP_ADAPTER_SUBFOLDER,
    IP_ADAPTER_WEIGHTS,
    ModelLoadError,
    in_hub_cache,
    unavailable_help,
)

from .settings import Settings


class ModelUnavailable(RuntimeError):
    """A model a tab needs is not available; the message says what it is and how to get it."""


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
        if self.settings.generation_size:
            return self.settings.generation_size
        return 1024 if self.device.type != "cpu" else 512

    # --- the estimator --------------------------------------------------------------------------------------------

    def chord_weights_available(self) -> bool:
        """Whether Chord's weights are local (configured file or hub cache), without loading or downloading."""
        return in_hub_cache(self.settings.checkpoint or CHORD_HUB_REPO, CHORD_CHECKPOINT_FILENAME)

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
            return classic("CHORD_ESTIMATOR=classic")
        if not self.chord_weights_available() and not settings.allow_downloads:
            if choice == "chord":
                reference = settings.checkpoint or CHORD_HUB_REPO
                raise ModelUnavailable(unavailable_help("The Chord checkpoint", reference, None, "CHORD_CHECKPOINT"))
            return classic("no Chord weights on this server and downloads are off")
        try:
            estimator = load_estimator(
                choice=choice,
                checkpoint=settings.checkpoint,
                device=self.device,
                dtype=self.dtype,
                processing_resolution=settings.processing_resolution,
                choice_label="CHORD_ESTIMATOR=classic",
            )
        except (ChordWeightsNotFoundError, ChordCheckpointError) as err:
            if choice == "chord":
                raise ModelUnavailable(str(err)) from err
            return classic(f"the Chord weights could not be loaded ({err})")
        if estimator.name == "chord":
            estimator.pipe.set_progress_bar_config(disable=False, desc="Chord chain")  # shown in the UI
        return estimator

    def estimator_label(self) -> str:
        """One line for the UI: which estimator runs (or will run) and why."""
        if self._estimator is not None:
            return describe_estimator(self._estimator)
        if self.settings.estimator == "classic":
            return "Classic estimator (CHORD_ESTIMATOR=classic)."
        if self.chord_weights_available():
            return "Chord (weights found; loaded on first use)."
        if self.settings.allow_downloads:
            return "Chord if its weights can be downloaded on first use, else the classic estimator."
        return "Classic estimator, the offline default (no Chord weights on this server). " + unavailable_help(
            "The Chord checkpoint", self.settings.checkpoint or CHORD_HUB_REPO, None, "CHORD_CHECKPOINT"
        )

    # --- SDXL -------------------------------------------------------------------------------------------------------

    def sdxl_available(self) -> bool:
        return self._generator is not None or in_hub_cache(self.settings.sdxl_model, "model_index.json")

    def generation_label(self) -> str:
        if self._generator is not None or self.sdxl_available():
            return f"SDXL `{self.settings.sdxl_model}` (loaded on first use)."
        if self.settings.allow_downloads:
            return (
                f"SDXL `{self.settings.sdxl_model}` is downloaded on first use ({DOWNLOAD_SIZES['sdxl']}); that "
                "takes a while once."
            )
        return unavailable_help("The SDXL model", self.settings.sdxl_model, "sdxl", "CHORD_SDXL_MODEL")

    def generator(self, controlnet: str | None = None, ip_adapter: bool = False) -> Any:
        """The material generator, with the ControlNet of kind `controlnet` swapped in and/or the IP-Adapter loaded.

        Raises:
            ModelUnavailable: SDXL (or the ControlNet / IP-Adapter) is not available; the message says how to get it.
        """
        with self._lock:
            if self._generator is None:
                if not self.sdxl_available() and not self.settings.allow_downloads:
                    raise ModelUnavailable(
                        unavailable_help("The SDXL model", self.settings.sdxl_model, "sdxl", "CHORD_SDXL_MODEL")
                    )
                try:
                    self._generator = load_generator(
                        self.settings.sdxl_model, estimator=self.estimator().pipe, device=self.device, dtype=self.dtype
                    )
                except ModelLoadError as err:
                    raise ModelUnavailable(str(err)) from err
            generator = self._generator
            if controlnet is not None:
                generator.controlnet = self._controlnet(controlnet)
            if ip_adapter:
                self._load_ip_adapter(generator)
            return generator

    def _controlnet(self, kind: str) -> Any:
        if kind not in self.settings.controlnets:
            raise ValueError(f"`controlnet` must be one of {tuple(self.settings.controlnets)}, got {kind!r}.")
        if kind not in self._controlnets:
            reference = self.settings.controlnets[kind]
            setting = f"CHORD_CONTROLNET_{kind.upper()}"
            if not in_hub_cache(reference, "config.json") and not self.settings.allow_downloads:
                raise ModelUnavailable(unavailable_help(f"The {kind} ControlNet", reference, "controlnet", setting))
            try:
                model = load_controlnet(reference, dtype=self.dtype)
            except ModelLoadError as err:
                raise ModelUnavailable(
                    unavailable_help(f"The {kind} ControlNet", reference, "controlnet", setting)
                    + f" (cause: {err.__cause__ or err})"
                ) from err
            self._controlnets[kind] = model.to(self.device)
        return self._controlnets[kind]

    def _load_ip_adapter(self, generator: Any) -> None:
        if self._ip_adapter_loaded or getattr(generator.base, "image_encoder", None) is not None:
            self._ip_adapter_loaded = True
            return
        reference = self.settings.ip_adapter
        if not in_hub_cache(reference, f"{IP_ADAPTER_SUBFOLDER}/{IP_ADAPTER_WEIGHTS}") and not (
            self.settings.allow_downloads
        ):
            raise ModelUnavailable(unavailable_help("The IP-Adapter", reference, "ip_adapter", "CHORD_IP_ADAPTER"))
        try:
            load_ip_adapter(generator.base, reference)
        except ModelLoadError as err:
            raise ModelUnavailable(
                unavailable_help("The IP-Adapter", reference, "ip_adapter", "CHORD_IP_ADAPTER")
                + f" (cause: {err.__cause__ or err})"
            ) from err
        generator.base.to(self.device)
        self._ip_adapter_loaded = True


def describe_estimator(estimator: LoadedEstimator) -> str:
    """The estimator as shown in the UI and recorded with results."""
    model = estimator.model
    if model.get("name") == "classic":
        return f"Classic estimator, the offline default (no weights): {model.get('why', '')}."
    source = model.get("checkpoint") or model.get("pretrained") or "Chord"
    return f"Chord ({source})."
