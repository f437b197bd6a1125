"""The app's settings, read from environment variables (so a Space or a server is configured without code).

| Variable | Default | Meaning |
|---|---|---|
| `CHORD_CHECKPOINT` | official hub repo | Chord weights: a `.safetensors` file or `owner/repo[/file]` |
| `CHORD_ESTIMATOR` | `auto` | `auto` (Chord when its weights are available, else classic), `chord`, `classic` |
| `CHORD_SDXL_MODEL` | SDXL base 1.0 | SDXL hub id or local diffusers folder for the generation tabs |
| `CHORD_CONTROLNET_EDGES` / `_LINEART` / `_DEPTH` | see `CONTROLNETS` | SDXL ControlNets of the Structure tab |
| `CHORD_IP_ADAPTER` | `h94/IP-Adapter` | IP-Adapter repo of the Image to Material tab |
| `CHORD_DEVICE` / `CHORD_DTYPE` | `auto` | As in the CLI (`cuda`, `mps`, `cpu`; `float16`, `bfloat16`, `float32`) |
| `CHORD_ALLOW_DOWNLOADS` | on, off under `HF_HUB_OFFLINE` | Whether a tab may download missing weights on first use |
| `CHORD_MAX_RESOLUTION` | 2048 | Largest accepted input side, in pixels |
| `CHORD_MAX_FILE_MB` | 64 | Largest accepted upload |
| `CHORD_PROCESSING_RESOLUTION` | 1024 | Estimator's working resolution (0 = the image's own) |
| `CHORD_GENERATION_SIZE` | 1024 (512 on CPU) | Side of generated textures |
| `CHORD_GENERATION_STEPS` | 30 | Default denoising steps |
| `CHORD_QUEUE_SIZE` | 32 | Jobs waiting in the queue before new ones are refused |
| `CHORD_CONCURRENCY` | 1 | Jobs running at once on the accelerator |
| `CHORD_WORKDIR` | a folder in the system temp dir | Where results are written |
| `CHORD_MAX_RESULTS` | 64 | Result folders kept (the oldest are deleted first) |
| `CHORD_RESULT_TTL` | 3600 | Seconds a result folder is kept |
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

from chord_pipeline.pipelines.generation.control import CONTROL_SIGNALS
from chord_pipeline.utils.hub import DEFAULT_IP_ADAPTER, DEFAULT_SDXL_MODEL, ESTIMATOR_CHOICES

CONTROLNETS: dict[str, str] = {kind: signal.default_controlnet for kind, signal in CONTROL_SIGNALS.items()}
_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off", "")


class SettingsError(ValueError):
    """An environment variable holds a value the app cannot use."""


def _integer(env: Mapping[str, str], name: str, default: int, minimum: int) -> int:
    text = env.get(name)
    if text is None or text.strip() == "":
        return default
    try:
        value = int(text)
    except ValueError:
        raise SettingsError(f"{name} must be an integer >= {minimum}, got {text!r}.") from None
    if value < minimum:
        raise SettingsError(f"{name} must be an integer >= {minimum}, got {text!r}.")
    return value


def _flag(env: Mapping[str, str], name: str, default: bool) -> bool:
    text = env.get(name)
    if text is None:
        return default
    if text.strip().lower() in _TRUE:
        return True
    if text.strip().lower() in _FALSE:
        return False
    raise SettingsError(f"{name} must be one of {_TRUE + _FALSE[:-1]}, got {text!r}.")


def _choice(env: Mapping[str, str], name: str, default: str, choices: tuple[str, ...]) -> str:
    value = env.get(name, default).strip().lower() or default
    if value not in choices:
        raise SettingsError(f"{name} must be one of {choices}, got {value!r}.")
    return value


@dataclasses.dataclass(frozen=True)
class Settings:
    """Everything the app is configured by; `Settings.from_env()` reads it from the environment."""

    checkpoint: str | None = None
    estimator: str = "auto"
    sdxl_model: str = DEFAULT_SDXL_MODEL
    controlnets: Mapping[str, str] = dataclasses.field(default_factory=lambda: dict(CONTROLNETS))
    ip_adapter: str = DEFAULT_IP_ADAPTER
    device: str = "auto"
    dtype: str = "auto"
    allow_downloads: bool = True
    max_resolution: int = 2048
    max_file_mb: int = 64
    processing_resolution: int = 1024
    generation_size: int | None = None
    generation_steps: int = 30
    queue_size: int = 32
    concurrency: int = 1
    workdir: Path = dataclasses.field(default_factory=lambda: Path(tempfile.gettempdir()) / "chord_app")
    max_results: int = 64
    result_ttl: int = 3600

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATOR_CHOICES:
            raise SettingsError(f"`estimator` must be one of {ESTIMATOR_CHOICES}, got {self.estimator!r}.")
        object.__setattr__(self, "workdir", Path(self.workdir).expanduser().resolve())

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides) -> Settings:
        """Settings from environment variables (see the module docstring); `overrides` win over them."""
        env = os.environ if env is None else env
        offline = env.get("HF_HUB_OFFLINE", "").strip().lower() in _TRUE
        generation_size = _integer(env, "CHORD_GENERATION_SIZE", 0, 0) or None
        values = dict(
            checkpoint=env.get("CHORD_CHECKPOINT") or None,
            estimator=_choice(env, "CHORD_ESTIMATOR", "auto", ESTIMATOR_CHOICES),
            sdxl_model=env.get("CHORD_SDXL_MODEL") or DEFAULT_SDXL_MODEL,
            controlnets={
                kind: env.get(f"CHORD_CONTROLNET_{kind.upper()}") or default for kind, default in CONTROLNETS.items()
            },
            ip_adapter=env.get("CHORD_IP_ADAPTER") or DEFAULT_IP_ADAPTER,
            device=env.get("CHORD_DEVICE") or "auto",
            dtype=env.get("CHORD_DTYPE") or "auto",
            allow_downloads=_flag(env, "CHORD_ALLOW_DOWNLOADS", not offline) and not offline,
            max_resolution=_integer(env, "CHORD_MAX_RESOLUTION", 2048, 64),
            max_file_mb=_integer(env, "CHORD_MAX_FILE_MB", 64, 1),
            processing_resolution=_integer(env, "CHORD_PROCESSING_RESOLUTION", 1024, 0),
            generation_size=generation_size,
            generation_steps=_integer(env, "CHORD_GENERATION_STEPS", 30, 1),
            queue_size=_integer(env, "CHORD_QUEUE_SIZE", 32, 1),
            concurrency=_integer(env, "CHORD_CONCURRENCY", 1, 1),
            workdir=Path(env.get("CHORD_WORKDIR") or Path(tempfile.gettempdir()) / "chord_app"),
            max_results=_integer(env, "CHORD_MAX_RESULTS", 64, 1),
            result_ttl=_integer(env, "CHORD_RESULT_TTL", 3600, 1),
        )
        values.update(overrides)
        return cls(**values)

    @property
    def results_dir(self) -> Path:
        return self.workdir / "results"

    @property
    def examples_dir(self) -> Path:
        return self.workdir / "examples"

    @property
    def max_file_size(self) -> int:
        return self.max_file_mb * 1024 * 1024
