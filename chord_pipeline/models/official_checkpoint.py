"""Reading the published Chord v1 checkpoint (`chord_v1.safetensors`) into this package's modules.

The official file is one state dict of the authors' `ChordModel`:

| official key prefix | becomes |
| --- | --- |
| `model.sd.unet.ConvIns.<kind>.` | `LegoUNet2DConditionModel.conv_ins.<kind>.` |
| `model.sd.unet.ConvOuts.<target>.` | `conv_outs.<target>.` |
| `model.sd.unet.FirstDownBlocks.<target>.` | `first_down_blocks.<target>.` |
| `model.sd.unet.LastUpBlocks.<target>.` | `last_up_blocks.<target>.` |
| `model.sd.unet.down_blocks.0.`, `model.sd.unet.up_blocks.<last>.` | dropped: always replaced by a target's copy |
| `model.sd.unet.` (the rest) | `unet.` (the shared body) |
| `model.sd.vae.` | the `AutoencoderKL` |
| `model.sd.text_encoder.[text_model.]` | the `CLIPTextModel` (4.x and 5.x namings both accepted) |
| `model.prior_light.{color, direction}` | the reference's distant light (checked, not needed) |
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import torch

from ..utils.hub import is_local_reference, is_offline, model_availability, reads_cache_only
from .configs import CHORD_CHECKPOINT_FILENAME, CHORD_HUB_REPO

OFFICIAL_PREFIX = "model.sd."
LEGO_PARTS = {  # official UNet sub-prefix -> this package's LEGO module
    "ConvIns.": "conv_ins.",
    "ConvOuts.": "conv_outs.",
    "FirstDownBlocks.": "first_down_blocks.",
    "LastUpBlocks.": "last_up_blocks.",
}
PRIOR_LIGHT_KEYS = ("model.prior_light.color", "model.prior_light.direction")  # `[3]` float32 each
TEXT_MODEL_PREFIX = "text_model."
OFFICIAL_COMPONENTS = ("unet", "vae", "text_encoder", "prior_light")  # see `rename_official_keys`


class ChordCheckpointError(ValueError):
    """The file is not a Chord checkpoint in the official layout (or does not match the configs)."""


class ChordWeightsNotFoundError(FileNotFoundError):
    """The Chord weights are not available; the message says how to get them."""


def weights_help(reference: str) -> str:
    return (
        f"The Chord v1 weights ({CHORD_CHECKPOINT_FILENAME}) are not available from {reference!r}. They are "
        f"published in the gated hub repository '{CHORD_HUB_REPO}': open its page, accept the licence terms, log in "
        "with `hf auth login` (or set HF_TOKEN), then run again; or download the file yourself and pass its local "
        "path (`--checkpoint path/to/chord_v1.safetensors` or `CHORD_CHECKPOINT=...`)."
    )


def resolve_checkpoint(checkpoint: str | os.PathLike | None = None) -> Path:
    """Local path of a Chord checkpoint, downloading it from the hub if needed.

    Whether the file is local or downloadable is decided first (`chord_pipeline.utils.hub.model_availability`: the
    local cache, then one hub probe bounded by about a second, remembered): a file that is not in the cache while
    the hub does not answer fails at once instead of sitting in `huggingface_hub`'s retries, and a cached file is
    read from the cache without asking the hub. Where the hub answers, the download (or the cache's update check)
    runs as usual.

    Args:
        checkpoint: A local `.safetensors` file; or a hub reference `"owner/repo"` (file `chord_v1.safetensors`)
            or `"owner/repo/path/in/repo.safetensors"`; `None` means the official repository. Downloads go
            through `huggingface_hub`, so its cache, `HF_HUB_OFFLINE` and `HF_TOKEN` apply.

    Raises:
        ChordWeightsNotFoundError: with instructions, when the file cannot be found or downloaded.
    """
    reference = str(checkpoint) if checkpoint is not None else CHORD_HUB_REPO
    local = Path(reference).expanduser()
    if local.is_file():
        return local
    if local.suffix == ".safetensors" and (local.is_absolute() or reference.startswith(".") or local.parent.exists()):
        raise ChordWeightsNotFoundError(f"No checkpoint file at {str(local)!r}. " + weights_help(reference))
    parts = reference.split("/")
    if len(parts) < 2 or not all(parts):
        raise ChordWeightsNotFoundError(
            f"`checkpoint` must be a local .safetensors file or a hub reference 'owner/repo[/file]', got "
            f"{reference!r}. " + weights_help(reference)
        )
    found = model_availability(reference, CHORD_CHECKPOINT_FILENAME)
    if not found.usable and not is_offline():  # offline, `hf_hub_download` says so itself without the network
        if is_local_reference(reference):
            message = f"No checkpoint at {reference!r}: {found.reason}. "
            raise ChordWeightsNotFoundError(message + weights_help(reference))
        raise ChordWeightsNotFoundError(
            f"The hub could not be reached: the file is {found.reason}. "
            + weights_help(reference)
            + " Behind a firewall or proxy that blocks the hub, set HF_HUB_OFFLINE=1 so that it is not tried."
        )
    repo_id, filename = "/".join(parts[:2]), "/".join(parts[2:]) or CHORD_CHECKPOINT_FILENAME
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import GatedRepoError, HfHubHTTPError, LocalEntryNotFoundError, RepositoryNotFoundError

    cache_only = {"local_files_only": True} if reads_cache_only(reference, found) else {}
    try:
        return Path(hf_hub_download(repo_id=repo_id, filename=filename, **cache_only))
    except GatedRepoError as error:
        raise ChordWeightsNotFoundError(f"Access to '{repo_id}' is gated. " + weights_help(reference)) from error
    except LocalEntryNotFoundError as error:
        why = (
            "HF_HUB_OFFLINE is set and the file is not in the local cache. "
            if is_offline()
            else "The hub could not be reached and the file is not in the local cache. "
        )
        raise ChordWeightsNotFoundError(why + weights_help(reference)) from error
    except RepositoryNotFoundError as error:
        raise ChordWeightsNotFoundError(
            f"The hub repository '{repo_id}' was not found (or you lack access). " + weights_help(reference)
        ) from error
    except HfHubHTTPError as error:
        raise ChordWeightsNotFoundError(f"Downloading failed ({error}). " + weights_help(reference)) from error


def rename_official_keys(keys: Iterable[str], num_up_blocks: int) -> dict[str, tuple[str, str]]:
    """Where each key of an official state dict goes: `{official key: (component, name in the component)}`.

    The components are `unet` (the LEGO UNet's names), `vae`, `text_encoder` (keys keep the file's naming, see
    `match_text_encoder_keys`) and `prior_light` (`color`, `direction`); the unused plain first down / last up block
    keys are left out. Only key names are read, so a file's tensors can be taken as they are needed.

    Raises:
        ChordCheckpointError: if any key is outside the official layout.
    """
    renamed, unexpected = {}, []
    unused = (f"{OFFICIAL_PREFIX}unet.down_blocks.0.", f"{OFFICIAL_PREFIX}unet.up_blocks.{num_up_blocks - 1}.")
    for key in keys:
        if key in PRIOR_LIGHT_KEYS:
            renamed[key] = ("prior_light", key.rsplit(".", 1)[-1])
        elif key.startswith(unused):
            continue
        elif key.startswith(OFFICIAL_PREFIX + "unet."):
            rest = key[len(OFFICIAL_PREFIX + "unet.") :]
            part = next((official for official in LEGO_PARTS if rest.startswith(official)), None)
            name = "unet." + rest if part is None else LEGO_PARTS[part] + rest[len(part) :]
            renamed[key] = ("unet", name)
        elif key.startswith(OFFICIAL_PREFIX + "vae."):
            renamed[key] = ("vae", key[len(OFFICIAL_PREFIX + "vae.") :])
        elif key.startswith(OFFICIAL_PREFIX + "text_encoder."):
            renamed[key] = ("text_encoder", key[len(OFFICIAL_PREFIX + "text_encoder.") :])
        else:
            unexpected.append(key)
    if unexpected:
        raise ChordCheckpointError(
            f"The checkpoint has {len(unexpected)} keys outside the Chord v1 layout, e.g. {unexpected[:5]}; it is "
            "not an official Chord checkpoint (expected keys under 'model.sd.unet.', 'model.sd.vae.', "
            "'model.sd.text_encoder.' and 'model.prior_light.')."
        )
    return renamed


def split_official_state_dict(
    state_dict: Mapping[str, torch.Tensor], num_up_blocks: int
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Splits an official state dict into (LEGO UNet, VAE, text encoder, prior light) state dicts.

    Keys are renamed to this package's modules (`rename_official_keys`); the unused plain first down / last up block
    keys are dropped. Text-encoder keys keep whatever naming the file uses (see `match_text_encoder_keys`).

    Raises:
        ChordCheckpointError: if any key is outside the official layout.
    """
    parts: dict[str, dict[str, torch.Tensor]] = {component: {} for component in OFFICIAL_COMPONENTS}
    for key, (component, name) in rename_official_keys(state_dict, num_up_blocks).items():
        parts[component][name] = state_dict[key]
    return parts["unet"], parts["vae"], parts["text_encoder"], parts["prior_light"]


def match_text_encoder_keys(
    text_state_dict: dict[str, torch.Tensor], expected_keys: set[str]
) -> dict[str, torch.Tensor]:
    """Renames text-encoder keys between the transformers 4.x (`text_model.` level) and 5.x (flat) namings,
    whichever the installed `CLIPTextModel` expects; drops a saved `position_ids` buffer it does not expect."""
    expects_prefix = any(key.startswith(TEXT_MODEL_PREFIX) for key in expected_keys)
    renamed = {}
    for key, value in text_state_dict.items():
        bare = key[len(TEXT_MODEL_PREFIX) :] if key.startswith(TEXT_MODEL_PREFIX) else key
        name = TEXT_MODEL_PREFIX + bare if expects_prefix else bare
        if name.endswith("position_ids") and name not in expected_keys:
            continue
        renamed[name] = value
    return renamed


def check_keys(component: str, loaded: Mapping[str, torch.Tensor], module: torch.nn.Module) -> None:
    """Raises `ChordCheckpointError` listing what is missing, unexpected or of the wrong shape."""
    expected = module.state_dict()
    missing = sorted(set(expected) - set(loaded))
    unexpected = sorted(set(loaded) - set(expected))
    wrong = sorted(k for k in set(expected) & set(loaded) if tuple(expected[k].shape) != tuple(loaded[k].shape))
    if missing or unexpected or wrong:
        details = []
        if missing:
            details.append(f"{len(missing)} missing (e.g. {missing[:4]})")
        if unexpected:
            details.append(f"{len(unexpected)} unexpected (e.g. {unexpected[:4]})")
        if wrong:
            shapes = [f"{k}: file {tuple(loaded[k].shape)} vs model {tuple(expected[k].shape)}" for k in wrong[:3]]
            details.append(f"{len(wrong)} of another shape ({'; '.join(shapes)})")
        raise ChordCheckpointError(
            f"The checkpoint's {component} does not match the configured architecture: {', '.join(details)}. "
            "Is this a Chord v1 checkpoint, and does `base_config` describe it?"
        )


def official_layout(unet: torch.nn.Module, vae: torch.nn.Module, text_encoder: torch.nn.Module) -> dict[str, tuple]:
    """The official state dict's keys and shapes for modules built from the configs (the inverse of
    `split_official_state_dict`): what a Chord v1 file for these configs holds, text-encoder keys in the
    transformers 4.x naming of the published file, the plain first down / last up block keys included.

    Args:
        unet: A `LegoUNet2DConditionModel` (its stored `prompt_embeds` are not in the file).
        vae: The `AutoencoderKL`.
        text_encoder: The `CLIPTextModel` (either transformers naming).

    Returns:
        `{official key: shape}`, shapes as tuples; works on meta-device modules.
    """
    layout: dict[str, tuple] = {}
    unet_prefix = OFFICIAL_PREFIX + "unet."
    ours_to_official = {ours: official for official, ours in LEGO_PARTS.items()}
    for key, value in unet.state_dict().items():
        if key == "prompt_embeds":
            continue
        part = next((ours for ours in ours_to_official if key.startswith(ours)), None)
        if part is None:
            layout[unet_prefix + key[len("unet.") :]] = tuple(value.shape)
        else:
            layout[unet_prefix + ours_to_official[part] + key[len(part) :]] = tuple(value.shape)
    first_target = unet.targets[0]
    plain_blocks = (
        ("down_blocks.0.", unet.first_down_blocks[first_target]),
        (f"up_blocks.{len(unet.unet.up_blocks) - 1}.", unet.last_up_blocks[first_target]),
    )
    for prefix, block in plain_blocks:
        for key, value in block.state_dict().items():
            layout[unet_prefix + prefix + key] = tuple(value.shape)
    for key, value in vae.state_dict().items():
        layout[OFFICIAL_PREFIX + "vae." + key] = tuple(value.shape)
    for key, value in text_encoder.state_dict().items():
        if not key.endswith("position_ids"):
            bare = key[len(TEXT_MODEL_PREFIX) :] if key.startswith(TEXT_MODEL_PREFIX) else key
            layout[OFFICIAL_PREFIX + "text_encoder." + TEXT_MODEL_PREFIX + bare] = tuple(value.shape)
    layout.update({key: (3,) for key in PRIOR_LIGHT_KEYS})
    return layout
