"""The Hugging Face hub, as every front end meets it: offline mode, the local cache, download sizes, and the
messages that say what is missing and how to get it.

One place for these facts, so that `chord estimate`, `chord generate`, the app and the training scripts explain a
missing model the same way.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from .validation import check_number

__all__ = [
    "AVAILABILITY_STATES",
    "CHECKPOINT_ENV",
    "DEFAULT_IP_ADAPTER",
    "DEFAULT_SDXL_MODEL",
    "DOWNLOAD_SIZES",
    "ESTIMATOR_CHOICES",
    "IP_ADAPTER_FILE",
    "IP_ADAPTER_SUBFOLDER",
    "IP_ADAPTER_WEIGHTS",
    "LORA_WEIGHTS",
    "PROBE_TIMEOUT",
    "PROBE_TTL",
    "SDXL_MODEL_ENV",
    "Availability",
    "ModelLoadError",
    "endpoint_answers",
    "hub_endpoint",
    "hub_load_errors",
    "hub_load_kwargs",
    "hub_reachable",
    "in_hub_cache",
    "is_local_reference",
    "is_offline",
    "missing_weights_message",
    "model_availability",
    "reads_cache_only",
    "unavailable_help",
    "unavailable_message",
]

# The models the front ends load by default, and the variables that name others.
CHECKPOINT_ENV = "CHORD_CHECKPOINT"  # the Chord checkpoint (file or hub reference)
ESTIMATOR_CHOICES: tuple[str, ...] = ("auto", "chord", "classic")  # Chord, the weightless estimator, or the best
SDXL_MODEL_ENV = "CHORD_SDXL_MODEL"
DEFAULT_SDXL_MODEL = "stabilityai/stable-diffusion-xl-base-1.0"
DEFAULT_IP_ADAPTER = "h94/IP-Adapter"
IP_ADAPTER_SUBFOLDER = "sdxl_models"
IP_ADAPTER_WEIGHTS = "ip-adapter_sdxl.safetensors"
IP_ADAPTER_FILE = f"{IP_ADAPTER_SUBFOLDER}/{IP_ADAPTER_WEIGHTS}"  # in its repository: what the cache is asked for
LORA_WEIGHTS = "pytorch_lora_weights.safetensors"  # the file diffusers loads from a LoRA repository by default
# Approximate download sizes, said when weights are missing.
DOWNLOAD_SIZES: dict[str, str] = {
    "sdxl": "SDXL base: ~6.9 GB of fp16 weights (UNet, VAE, two text encoders)",
    "controlnet": "an SDXL ControlNet: ~2.5 GB",
    "ip_adapter": "the SDXL IP-Adapter with its image encoder: ~0.7 GB (weights) plus the encoder",
    "lora": "a LoRA: usually 10-400 MB",
}
_TRUE = ("1", "true", "yes", "on")
# The hub probe: how long one may take, and how long its answer is remembered (per endpoint).
PROBE_TIMEOUT = 1.0
PROBE_TTL = 300.0
AVAILABILITY_STATES = ("local", "downloadable", "unavailable")


class ModelLoadError(RuntimeError):
    """A model (SDXL, a ControlNet, a LoRA, the IP-Adapter, a model to train from) could not be loaded; the
    message says what is missing and how to get it."""


def is_offline() -> bool:
    """Whether `HF_HUB_OFFLINE` is set to a true value (nothing is downloaded, only the cache is read)."""
    return os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in _TRUE


def is_local_reference(reference: str) -> bool:
    """Whether a model reference names a local path rather than a hub id (`owner/repo`)."""
    return Path(reference).expanduser().exists() or reference.startswith((".", "/", "~")) or os.sep in reference[:1]


def in_hub_cache(reference: str, filename: str) -> bool:
    """Whether `reference` is a local path, or a hub repo (or `repo/file`) whose `filename` is in the local cache.

    Reads the cache only: never touches the network.
    """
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


def hub_endpoint() -> str:
    """The hub's base URL as `huggingface_hub` downloads from it (`HF_ENDPOINT`, default the public hub)."""
    from huggingface_hub import constants

    return constants.ENDPOINT.rstrip("/")


_probes: dict[str, tuple[float, bool]] = {}  # endpoint -> (when it was probed, whether it answered)
_probe_lock = threading.Lock()


def endpoint_answers(url: str, timeout: float) -> bool:
    """Whether an HTTP server answers a HEAD request for `url` within `timeout` seconds (a socket timeout).

    Any answer below 500 counts, a refusal included (401, 404, 429...: the hub is there, it refused this request);
    a 5xx is what a proxy says when it cannot reach the hub itself (502, 504), so it counts as no answer.
    """
    try:
        with urllib.request.urlopen(urllib.request.Request(url, method="HEAD"), timeout=timeout):
            return True
    except urllib.error.HTTPError as error:
        return error.code < 500
    except (OSError, ValueError):  # refused, unresolvable, timed out, a proxy that fails, a malformed URL
        return False


def _probe(url: str, timeout: float) -> bool:
    """`endpoint_answers` waited for at most a little over `timeout`: in a daemon thread, so that a name resolution
    that ignores the socket timeout holds neither the caller nor the interpreter's exit."""
    answered: list[bool] = []
    thread = threading.Thread(
        target=lambda: answered.append(endpoint_answers(url, timeout)), name="hub-probe", daemon=True
    )
    thread.start()
    thread.join(timeout + 0.25)
    return bool(answered) and answered[0]


def hub_reachable(timeout: float = PROBE_TIMEOUT, refresh: bool = False) -> bool:
    """Whether the Hugging Face hub answers within `timeout` seconds, decided once and remembered.

    Under `HF_HUB_OFFLINE` this is `False` without touching the network. Otherwise one HEAD request goes to
    `hub_endpoint()` (proxies from the environment apply, as for `huggingface_hub`), bounded by `timeout` even when
    name resolution hangs; its answer is kept for `PROBE_TTL` seconds. `refresh=True` checks again. A machine
    behind a firewall therefore waits at most about `timeout` once, instead of sitting in `huggingface_hub`'s
    retries on every request. Concurrent callers share one probe.
    """
    if is_offline():
        return False
    check_number("timeout", timeout, 0.0, exclusive_minimum=True, expected="a positive number of seconds")
    endpoint = hub_endpoint()
    with _probe_lock:
        probed = _probes.get(endpoint)
        if probed is not None and not refresh and time.monotonic() - probed[0] < PROBE_TTL:
            return probed[1]
        reachable = _probe(endpoint + "/api/models?limit=1", timeout)
        _probes[endpoint] = (time.monotonic(), reachable)
        return reachable


@dataclasses.dataclass(frozen=True)
class Availability:
    """Where a model stands for this process.

    Args:
        state (`str`): `"local"` (a local path, or in the hub cache), `"downloadable"` (the hub answers and
            downloads are allowed: it is fetched on first use; a gated repository may still refuse) or
            `"unavailable"`.
        reason (`str`): Why, in a few words a user can act on.
        hint (`str`, *optional*): For an unavailable model, what to do about it (one sentence).
    """

    state: str
    reason: str
    hint: str = ""

    @property
    def usable(self) -> bool:
        """Whether loading it is worth trying (it is local, or can be downloaded)."""
        return self.state != "unavailable"


def model_availability(
    reference: str,
    filename: str,
    allow_downloads: bool | None = None,
    timeout: float = PROBE_TIMEOUT,
    refresh: bool = False,
) -> Availability:
    """Whether the model `reference` (a local path, `owner/repo` or `owner/repo/file`) can be loaded, without
    loading or downloading it: the file `filename` of the repository is looked up in the local cache, then the hub
    is probed once (`hub_reachable`).

    Args:
        reference: The model, as the loaders take it.
        filename: A file the model's repository must have (`"model_index.json"` for a diffusers pipeline).
        allow_downloads: Whether a missing model may be downloaded (default: unless `HF_HUB_OFFLINE` is set).
        timeout, refresh: As `hub_reachable`.
    """
    if in_hub_cache(reference, filename):
        return Availability("local", "found locally")
    if is_local_reference(reference):
        return Availability("unavailable", f"there is no file or folder at {reference!r}", "Check the path.")
    local_copy = "or give a local copy (a file or folder, or a hub cache filled on a machine with access)."
    if is_offline():
        hint = f"Unset HF_HUB_OFFLINE (or run once with network access) to download it, {local_copy}"
        return Availability("unavailable", "not in the local cache, and HF_HUB_OFFLINE is set", hint)
    if allow_downloads is False:
        hint = f"Allow downloads (CHORD_ALLOW_DOWNLOADS=1) to fetch it, {local_copy}"
        return Availability("unavailable", "not in the local cache, and downloads are off", hint)
    if not hub_reachable(timeout, refresh):
        why = f"not in the local cache, and the hub (`{hub_endpoint()}`) did not answer within {timeout:g} s"
        hint = (
            "Check the network or the proxy (HF_ENDPOINT, HTTPS_PROXY); behind a firewall that blocks the hub, set "
            f"HF_HUB_OFFLINE=1 so that it is not tried, {local_copy}"
        )
        return Availability("unavailable", why, hint)
    return Availability("downloadable", "not in the local cache; downloaded on first use")


def reads_cache_only(reference: str, availability: Availability) -> bool:
    """Whether loading `reference` should read the local cache only (`local_files_only=True`): it is a hub model
    found in the cache (`availability.state == "local"`) and the hub does not answer now (or `HF_HUB_OFFLINE`).

    Without it `huggingface_hub` would first ask the hub whether the cached copy is current, and sit in its retries
    before falling back to the cache. When the hub answers, loads check for updates as usual.
    """
    return availability.state == "local" and not is_local_reference(reference) and not hub_reachable()


def unavailable_message(what: str, reference: str, size_key: str | None, availability: Availability) -> str:
    """A multi-line message for a model that is neither local nor downloadable (a command's error): which, why,
    how big it is, and what to do."""
    lines = [f"could not load {what} {reference!r}: {availability.reason}."]
    if size_key is not None and not is_local_reference(reference):
        lines.append(
            f"  it downloads {DOWNLOAD_SIZES[size_key]} (approximate; other models vary) on first use, into the hub "
            "cache (HF_HOME, default ~/.cache/huggingface)."
        )
    if availability.hint:
        lines.append(f"  {availability.hint}")
    return "\n".join(lines)


def hub_load_kwargs(
    what: str, reference: str, filename: str, size_key: str | None, allow_downloads: bool | None = None
) -> dict[str, Any]:
    """Decides, before a `from_pretrained`-style load and without loading or downloading, whether `reference` can
    load (`model_availability`), and how: the keyword arguments for the loader (`{"local_files_only": True}` when
    it must read the cache only, see `reads_cache_only`; else none).

    Args:
        what: How messages name the model (`"the SDXL model"`).
        reference, filename, allow_downloads: As `model_availability`.
        size_key: Its entry in `DOWNLOAD_SIZES` (`None`: no size said).

    Raises:
        ModelLoadError: The model is neither local nor downloadable; the message names it and says why (the hub
            did not answer, `HF_HUB_OFFLINE`, downloads off, a missing path) and what to do.
    """
    found = model_availability(reference, filename, allow_downloads)
    if not found.usable:
        raise ModelLoadError(unavailable_message(what, reference, size_key, found))
    return {"local_files_only": True} if reads_cache_only(reference, found) else {}


def hub_load_errors() -> tuple[type[BaseException], ...]:
    """The exceptions a `from_pretrained` raises when weights are missing, unreadable or not downloadable."""
    errors: list[type[BaseException]] = [OSError, ValueError]
    from huggingface_hub import errors as hub_errors

    errors.extend(
        getattr(hub_errors, name)
        for name in ("HfHubHTTPError", "LocalEntryNotFoundError", "OfflineModeIsEnabled")
        if isinstance(getattr(hub_errors, name, None), type)
    )
    return tuple(errors)


def missing_weights_message(what: str, reference: str, size_key: str, error: BaseException) -> str:
    """A multi-line message for weights that failed to load: why, how big the download is, what to do."""
    offline = is_offline()
    if is_local_reference(reference):
        return f"could not load {what} from the folder {reference!r}: {error}"
    lines = [
        f"could not load {what} {reference!r}: it is not in the local Hugging Face cache"
        + (" and HF_HUB_OFFLINE is set, so nothing is downloaded." if offline else " and could not be downloaded."),
        f"  it downloads {DOWNLOAD_SIZES[size_key]} (approximate; other models vary) on first use, into the hub cache"
        " (HF_HOME, default ~/.cache/huggingface).",
    ]
    if offline:
        lines.append("  unset HF_HUB_OFFLINE (or run once online) to download it, or pass a local folder.")
    else:
        lines.append(
            "  check the network and the id; for a gated model accept its licence on huggingface.co and log in "
            "(`hf auth login` or HF_TOKEN); or pass a local folder."
        )
    lines.append(f"  (cause: {type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''})")
    return "\n".join(lines)


def unavailable_help(what: str, reference: str, size_key: str | None, setting: str, hint: str | None = None) -> str:
    """One paragraph for a server (the app): `what` is not available, how big it is, and how to enable it: `hint`
    (an `Availability.hint`: what to do about the reason it is unavailable here) when given, else every way."""
    size = f" ({DOWNLOAD_SIZES[size_key]})" if size_key else ""
    if hint:
        return (
            f"{what} `{reference}` is not available on this server{size}. {hint} A local copy goes in `{setting}`; "
            "gated models also need their licence accepted on the Hugging Face hub and `HF_TOKEN` set. Then restart "
            "the app."
        )
    return (
        f"{what} `{reference}` is not available on this server{size}. To enable it: run once with downloads allowed "
        f"(unset `HF_HUB_OFFLINE`, `CHORD_ALLOW_DOWNLOADS=1`; gated models also need their licence accepted on the "
        f"Hugging Face hub and `HF_TOKEN` set), or point `{setting}` at a local copy, then restart the app."
    )
