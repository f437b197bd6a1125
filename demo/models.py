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

import argparse
import threading
from pathlib import Path
from typing import Any

from chord_pipeline.cli.estimate import Estimator, classic_estimator, load_estimator
from chord_pipeline.cli.generate import (
    DOWNLOAD_SIZES,
    IP_ADAPTER_SUBFOLDER,
    IP_ADAPTER_WEIGHTS,
    ModelLoadError,
    load_generator,
)
from chord_pipeline.models.configs import CHORD_CHECKPOINT_FILENAME, CHORD_HUB_REPO
from chord_pipeline.utils.devices import choose_device, resolve_dtype

from .settings import Settings


class ModelUnavailable(RuntimeError):
    """A model a tab needs is not available; the message says what it is and how to get it."""


def _in_hub_cache(reference: str, filename: str) -> bool:
    """Whether `reference` is a local path, or a hub repo (or `repo/file`) whose `filename` is in the local cache."""
    local = Path(reference).expanduser()
    if local.exists():
        return True
    parts = reference.split("/")
    if local.is_absolute() or reference.startswith((".", "~")) or len(parts) < 2:
        return False
    repo_id, inner = "/".join(parts[:2]), "/".join(parts[2:]) or filename
    from huggingface_hub import try_to_load_from_cache
    from huggingface_hub.errors import HFValidationError

    try:
        return isinstance(try_to_load_from_cache(repo_id, inner), str)
    except HFValidationError:
        return False


def _help(what: str, reference: str, size_key: str | None, setting: str) -> str:
    size = f" ({DOWNLOAD_SIZES[size_key]})" if size_key else ""
    return (
        f"{what} `{reference}` is not available on this server{size}. To enable it: run once with downloads allowed "
        f"(unset `HF_HUB_OFFLINE`, `CHORD_ALLOW_DOWNLOADS=1`; gated models also need their licence accepted on the "
        f"Hugging Face hub and `HF_TOKEN` set), or point `{setting}` at a local copy, then restart the app."
    )


class ModelManager:
    """Loads and holds the app's models.

    Args:
        settings: Model ids, device, dtype and whether downloads are allowed.
        estimator: A ready `chord_pipeline.cli.estimate.Estimator` to use instead of loading one (tests, notebooks).
        generator: A ready `ChordMaterialGenerator` to use instead of loading SDXL (tests: tiny components).
        controlnets: Ready ControlNet models by kind (`"edges"`, `"lineart"`, `"depth"`), same purpose.
    """

    def __init__(
        self,
        settings: Settings,
        estimator: Estimator | None = None,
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

    def _arguments(self) -> argparse.Namespace:
        """The options of `chord estimate` / `chord generate` that this app's settings stand for."""
        return argparse.Namespace(
            pretrained=None,
            checkpoint=self.settings.checkpoint,
            base_config=None,
            estimator=self.settings.estimator,
            padding=None,
            resolution=self.settings.processing_resolution,
            tiled=False,
            grid_search_view=None,
            device=self.settings.device,
            dtype=self.settings.dtype,
            device_resolved=self.device,
            dtype_resolved=self.dtype,
            model_resolved=self.settings.sdxl_model,
            variant="auto",
            controlnet=None,
            lora=[],
            lora_scale=1.0,
            ip_image=None,
            ip_adapter=self.settings.ip_adapter,
            quiet=False,
        )

    # --- the estimator --------------------------------------------------------------------------------------------

    def chord_weights_available(self) -> bool:
        """Whether Chord's weights are local (configured file or hub cache), without loading or downloading."""
        return _in_hub_cache(self.settings.checkpoint or CHORD_HUB_REPO, CHORD_CHECKPOINT_FILENAME)

    def estimator(self) -> Estimator:
        """The estimator, loaded on first call (Chord when possible, else classic; `Estimator.model` says which)."""
        with self._lock:
            if self._estimator is None:
                self._estimator = self._load_estimator()
            return self._estimator

    def _load_estimator(self) -> Estimator:
        from chord_pipeline.models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError

        args = self._arguments()
        choice = self.settings.estimator
        if choice == "classic":
            return classic_estimator(args, "CHORD_ESTIMATOR=classic")
        if not self.chord_weights_available() and not self.settings.allow_downloads:
            if choice == "chord":
                raise ModelUnavailable(
                    _help("The Chord checkpoint", args.checkpoint or CHORD_HUB_REPO, None, "CHORD_CHECKPOINT")
                )
            return classic_estimator(args, "no Chord weights on this server and downloads are off")
        try:
            estimator = load_estimator(args)
        except (ChordWeightsNotFoundError, ChordCheckpointError) as err:
            if choice == "chord":
                raise ModelUnavailable(str(err)) from err
            return classic_estimator(args, f"the Chord weights could not be loaded ({err})")
        if estimator.model.get("name") == "chord":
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
        return "Classic estimator, the offline default (no Chord weights on this server). " + _help(
            "The Chord checkpoint", self.settings.checkpoint or CHORD_HUB_REPO, None, "CHORD_CHECKPOINT"
        )

    # --- SDXL -------------------------------------------------------------------------------------------------------

    def sdxl_available(self) -> bool:
        return self._generator is not None or _in_hub_cache(self.settings.sdxl_model, "model_index.json")

    def generation_label(self) -> str:
        if self._generator is not None or self.sdxl_available():
            return f"SDXL `{self.settings.sdxl_model}` (loaded on first use)."
        if self.settings.allow_downloads:
            return (
                f"SDXL `{self.settings.sdxl_model}` is downloaded on first use ({DOWNLOAD_SIZES['sdxl']}); that "
                "takes a while once."
            )
        return _help("The SDXL model", self.settings.sdxl_model, "sdxl", "CHORD_SDXL_MODEL")

    def generator(self, controlnet: str | None = None, ip_adapter: bool = False) -> Any:
        """The material generator, with the ControlNet of kind `controlnet` swapped in and/or the IP-Adapter loaded.

        Raises:
            ModelUnavailable: SDXL (or the ControlNet / IP-Adapter) is not available; the message says how to get it.
        """
        with self._lock:
            if self._generator is None:
                if not self.sdxl_available() and not self.settings.allow_downloads:
                    raise ModelUnavailable(
                        _help("The SDXL model", self.settings.sdxl_model, "sdxl", "CHORD_SDXL_MODEL")
                    )
                try:
                    self._generator = load_generator(self._arguments(), self.estimator().pipe)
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
            if not _in_hub_cache(reference, "config.json") and not self.settings.allow_downloads:
                raise ModelUnavailable(_help(f"The {kind} ControlNet", reference, "controlnet", setting))
            from diffusers import ControlNetModel

            try:
                model = ControlNetModel.from_pretrained(reference, torch_dtype=self.dtype)
            except (OSError, ValueError) as err:
                raise ModelUnavailable(
                    _help(f"The {kind} ControlNet", reference, "controlnet", setting) + f" (cause: {err})"
                ) from err
            self._controlnets[kind] = model.to(self.device)
        return self._controlnets[kind]

    def _load_ip_adapter(self, generator: Any) -> None:
        if self._ip_adapter_loaded or getattr(generator.base, "image_encoder", None) is not None:
            self._ip_adapter_loaded = True
            return
        reference = self.settings.ip_adapter
        if not _in_hub_cache(reference, f"{IP_ADAPTER_SUBFOLDER}/{IP_ADAPTER_WEIGHTS}") and not (
            self.settings.allow_downloads
        ):
            raise ModelUnavailable(_help("The IP-Adapter", reference, "ip_adapter", "CHORD_IP_ADAPTER"))
        try:
            generator.base.load_ip_adapter(reference, subfolder=IP_ADAPTER_SUBFOLDER, weight_name=IP_ADAPTER_WEIGHTS)
        except (OSError, ValueError) as err:
            raise ModelUnavailable(
                _help("The IP-Adapter", reference, "ip_adapter", "CHORD_IP_ADAPTER") + f" (cause: {err})"
            ) from err
        generator.base.to(self.device)
        self._ip_adapter_loaded = True


def describe_estimator(estimator: Estimator) -> str:
    """The estimator as shown in the UI and recorded with results."""
    model = estimator.model
    if model.get("name") == "classic":
        return f"Classic estimator, the offline default (no weights): {model.get('why', '')}."
    source = model.get("checkpoint") or model.get("pretrained") or "Chord"
    return f"Chord ({source})."
