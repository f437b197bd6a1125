"""Loading the official Chord v1 checkpoint (`chord_v1.safetensors`) into this package's modules.

`chord_pipeline.models.official_checkpoint` knows the layout (and stays free of diffusers and transformers, so the
CLI's error handling imports it cheaply); this module builds the modules and fills them.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import torch
from accelerate import init_empty_weights
from diffusers import AutoencoderKL
from safetensors import safe_open
from transformers import CLIPTextConfig, CLIPTextModel, CLIPTokenizer

from ..maps import SD2_PROMPT_TOKEN_IDS, TARGET_PROMPTS
from .configs import (
    PROMPT_LENGTH,
    SD2_PAD_TOKEN_ID,
    SD21_BASE_TEXT_ENCODER_CONFIG,
    SD21_BASE_UNET_CONFIG,
    SD21_BASE_VAE_CONFIG,
)
from .lego_unet import LegoUNet2DConditionModel
from .official_checkpoint import check_keys, match_text_encoder_keys, rename_official_keys

try:  # transformers >= 5
    from transformers.initialization import no_init_weights
except ImportError:  # transformers 4.x
    from transformers.modeling_utils import no_init_weights

__all__ = [
    "assign_text_encoder",
    "build_official_modules",
    "compute_prompt_embeddings",
    "convert_weights",
    "load_official_checkpoint",
    "map_official_tensors",
    "read_base_config",
    "read_official_keys",
]


class PhaseClock:
    """Adds the seconds since the previous mark to `timings[phase]` at each mark (nothing when `timings` is None)."""

    def __init__(self, timings: dict[str, float] | None):
        self.timings = timings
        self.last = time.perf_counter()

    def mark(self, phase: str) -> None:
        now = time.perf_counter()
        if self.timings is not None:
            self.timings[phase] = self.timings.get(phase, 0.0) + now - self.last
        self.last = now


def read_official_keys(path: str | os.PathLike, num_up_blocks: int) -> dict[str, tuple[str, str]]:
    """`rename_official_keys` of a safetensors file's keys (its header only: no tensor is read).

    Raises:
        ValueError: naming `checkpoint`, if the file is not a readable safetensors file.
        ChordCheckpointError: if a key is outside the official layout.
    """
    try:
        with safe_open(str(path), framework="pt") as file:
            keys = list(file.keys())
    except Exception as error:  # safetensors raises its own error types for corrupt headers
        raise ValueError(f"`checkpoint` {str(path)!r} is not a readable safetensors file: {error}") from error
    return rename_official_keys(keys, num_up_blocks)


def map_official_tensors(
    path: str | os.PathLike, renamed: Mapping[str, tuple[str, str]], components: tuple[str, ...]
) -> dict[str, dict[str, torch.Tensor]]:
    """The tensors of these components (`{component: {name: tensor}}`), memory-mapped, not read.

    `safe_open` maps the file copy-on-write once per opening and each tensor is a view of that mapping, so nothing
    is copied: a page is read from the page cache (or the disk) when the tensor is first used, and stays shared
    with the cache until written. Tensors of components opened together keep the whole mapping alive; open the
    text encoder apart from the UNet and VAE so that its pages are released with it.
    """
    parts: dict[str, dict[str, torch.Tensor]] = {component: {} for component in components}
    with safe_open(str(path), framework="pt") as file:
        for key, (component, name) in renamed.items():
            if component in parts:
                parts[component][name] = file.get_tensor(key)
    return parts


def build_official_modules(
    unet_config: dict, vae_config: dict, text_config: dict
) -> tuple[LegoUNet2DConditionModel, AutoencoderKL, CLIPTextModel]:
    """The LEGO UNet, VAE and CLIP text encoder of these configs on the meta device.

    Nothing is allocated and nothing initialised: the weights are assigned afterwards, and initialising meta tensors
    still costs milliseconds per parameter, so `no_init_weights` skips it (as `from_pretrained` does).
    """
    with init_empty_weights(), no_init_weights():
        unet = LegoUNet2DConditionModel(unet_config)
        vae = AutoencoderKL.from_config(vae_config)
        text_encoder = CLIPTextModel(CLIPTextConfig(**text_config))
    return unet, vae, text_encoder


def assign_text_encoder(text_encoder: CLIPTextModel, state: Mapping[str, torch.Tensor]) -> CLIPTextModel:
    """Assigns the file's weights to a meta-built text encoder for a float32 forward; returns it in eval mode.

    Every weight is converted to float32 once, except the token table (49,408 rows, of which the prompts read about
    ten): it keeps the file's dtype and what a lookup returns is converted, which gives exactly the values of a
    lookup in a converted table (the conversion is elementwise) without converting the rest.
    """
    table = text_encoder.get_input_embeddings().weight
    table_key = next(key for key, value in text_encoder.named_parameters() if value is table)
    weights = {key: value if key == table_key else value.float() for key, value in state.items()}
    text_encoder.load_state_dict(weights, strict=True, assign=True)
    text_encoder.get_input_embeddings().register_forward_hook(lambda module, args, output: output.float())
    return text_encoder.eval()


def convert_weights(
    state: Mapping[str, torch.Tensor], torch_dtype: torch.dtype, memory_format: torch.memory_format
) -> dict[str, torch.Tensor]:
    """Each tensor in `torch_dtype`, the 4-D ones also in `memory_format`, in one conversion (none where they
    already are)."""
    return {
        key: value.to(torch_dtype, memory_format=memory_format if value.dim() == 4 else torch.preserve_format)
        for key, value in state.items()
    }


def load_official_checkpoint(
    path: str | os.PathLike,
    unet_config: dict,
    vae_config: dict,
    text_config: dict,
    torch_dtype: torch.dtype,
    prompt_embeddings: Callable[[CLIPTextModel], Mapping[str, torch.Tensor]],
    memory_format: torch.memory_format = torch.preserve_format,
    timings: dict[str, float] | None = None,
    embeddings: Mapping[str, torch.Tensor] | None = None,
) -> tuple[LegoUNet2DConditionModel, AutoencoderKL]:
    """The UNet (with its prompt embeddings) and VAE of an official-layout checkpoint, in eval mode.

    The modules are built on the meta device and the file's memory-mapped tensors assigned to them: in the file's
    dtype and layout they are the mapped tensors themselves (no copy), otherwise each is converted once, dtype and
    layout together, straight from the mapping (`convert_weights`). The text encoder computes in float32 as the
    reference does (`assign_text_encoder`), is run once by `prompt_embeddings` and dropped, its mapping with it.

    Args:
        path: The local `.safetensors` file.
        unet_config, vae_config, text_config: The architectures (`chord_pipeline.models.configs` for Chord v1).
        torch_dtype: Dtype of the UNet's and VAE's weights.
        prompt_embeddings: The float32 text encoder (the file's weights) -> `{target: [77, dim] embedding}`.
        memory_format: Layout of their 4-D (convolution) weights: the one the pipeline will use
            (`torch.channels_last`), so that it need not copy them again; by default the file's.
        timings: If given, the seconds of each phase (`read`, `split`, `build`, `check`, `text`, `assign`) are
            added to it.
        embeddings: The prompt embeddings, already computed from this file (`chord_pipeline.models.prompt_cache`):
            the text encoder's keys are still checked, but its weights are neither converted nor run.

    Raises:
        ValueError: if the file is not a safetensors file; `ChordCheckpointError` if it is not in the official
            layout of these configs.
    """
    clock = PhaseClock(timings)
    renamed = read_official_keys(path, num_up_blocks=len(unet_config["up_block_types"]))
    clock.mark("split")
    networks = map_official_tensors(path, renamed, ("unet", "vae"))
    text_state = map_official_tensors(path, renamed, ("text_encoder",))["text_encoder"]
    clock.mark("read")
    unet, vae, text_encoder = build_official_modules(unet_config, vae_config, text_config)
    clock.mark("build")
    text_state = match_text_encoder_keys(text_state, set(text_encoder.state_dict()))
    check_keys("text encoder", text_state, text_encoder)
    check_keys("VAE", networks["vae"], vae)
    check_keys("UNet", {**networks["unet"], "prompt_embeds": unet.prompt_embeds}, unet)
    clock.mark("check")
    if embeddings is None:
        embeddings = prompt_embeddings(assign_text_encoder(text_encoder, text_state))
    del text_state, text_encoder
    clock.mark("text")
    weights = {component: convert_weights(state, torch_dtype, memory_format) for component, state in networks.items()}
    # The converted tensors' sources go with their mapping; the tensors kept as they are come from a mapping of
    # their own, so the pages read for the conversions are not held by the pipeline.
    as_is = {
        key: (component, name)
        for key, (component, name) in renamed.items()
        if component in weights and weights[component][name] is networks[component][name]
    }
    del networks
    for component, state in map_official_tensors(path, as_is, tuple(weights)).items():
        weights[component].update(state)
    weights["unet"]["prompt_embeds"] = torch.stack([embeddings[name] for name in unet.targets]).to(torch_dtype)
    unet.load_state_dict(weights.pop("unet"), strict=True, assign=True)
    vae.load_state_dict(weights.pop("vae"), strict=True, assign=True)
    clock.mark("assign")
    return unet.eval(), vae.eval()


def read_base_config(base_config: str | os.PathLike | None) -> tuple[dict, dict, dict, Path | None]:
    """UNet, VAE and text-encoder configs (and a tokenizer folder, if any) from a folder or the built-in SD 2.1."""
    if base_config is None:
        return dict(SD21_BASE_UNET_CONFIG), dict(SD21_BASE_VAE_CONFIG), dict(SD21_BASE_TEXT_ENCODER_CONFIG), None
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
    # One pass for the three prompts streams the weights once instead of three times; each row is computed as
    # alone, up to float32 summation order (<= 5.4e-6).
    with torch.no_grad():
        hidden = text_encoder(torch.tensor(list(ids.values()), device=text_encoder.device)).last_hidden_state
    return {name: state.float() for name, state in zip(ids, hidden, strict=True)}
