"""Where the estimator's training starts: Stable Diffusion 2.1 weights, a Chord checkpoint, or a random tiny model.

- `lego_unet_from_stable_diffusion`: the paper's initialisation ("all experiments are initialized using SD 2.1"):
  the shared body is the SD UNet, and every LEGO part starts as a copy of the block it stands in for: each input
  convolution from `conv_in`, each target's first down block, last up block and output convolution from
  `down_blocks[0]`, `up_blocks[-1]` and `conv_out`. The per-target prompt embeddings are computed once with the SD
  text encoder and stored in the UNet.
- `load_chord_components`: fine-tuning from a `ChordPipeline.save_pretrained` folder (a training checkpoint is one)
  or a file in the official checkpoint layout.
- `random_components`: a model from configs with random weights (`TINY_MODEL_CONFIG` for tests and notebooks).
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

import torch
from diffusers import AutoencoderKL, DDIMScheduler, UNet2DConditionModel

from ..models.configs import CHORD_SCHEDULER_CONFIG
from ..models.lego_unet import INPUT_KINDS, TARGETS, LegoUNet2DConditionModel
from ..utils.hub import ModelLoadError  # the model to start from could not be loaded

__all__ = [
    "TINY_MODEL_CONFIG",
    "ModelLoadError",
    "chord_scheduler",
    "lego_unet_from_stable_diffusion",
    "load_chord_components",
    "load_stable_diffusion_components",
    "random_components",
    "read_model_config",
]

# A two-level UNet and VAE small enough to train for a few hundred steps on a CPU at 32-64 px (size multiple 4).
TINY_MODEL_CONFIG: dict[str, Any] = {
    "unet": {
        "block_out_channels": [32, 64],
        "layers_per_block": 1,
        "down_block_types": ["DownBlock2D", "CrossAttnDownBlock2D"],
        "up_block_types": ["CrossAttnUpBlock2D", "UpBlock2D"],
        "attention_head_dim": [2, 4],
        "cross_attention_dim": 32,
        "norm_num_groups": 8,
        "use_linear_projection": True,
        "in_channels": 4,
        "out_channels": 4,
        "sample_size": 16,
    },
    "vae": {
        "block_out_channels": [16, 32],
        "down_block_types": ["DownEncoderBlock2D", "DownEncoderBlock2D"],
        "up_block_types": ["UpDecoderBlock2D", "UpDecoderBlock2D"],
        "layers_per_block": 1,
        "latent_channels": 4,
        "norm_num_groups": 8,
        "sample_size": 32,
        "scaling_factor": 0.18215,
    },
}


def chord_scheduler() -> DDIMScheduler:
    """The zero-terminal-SNR v-prediction schedule of Chord (reference section 3), for both phases."""
    return DDIMScheduler.from_config(CHORD_SCHEDULER_CONFIG)


def _public_config(config: Any) -> dict[str, Any]:
    return {key: value for key, value in dict(config).items() if not key.startswith("_")}


def lego_unet_from_stable_diffusion(
    unet: UNet2DConditionModel,
    input_kinds: tuple[str, ...] = INPUT_KINDS,
    targets: tuple[str, ...] = TARGETS,
) -> LegoUNet2DConditionModel:
    """A `LegoUNet2DConditionModel` whose body is `unet` and whose LEGO parts are copies of the blocks they replace.

    Args:
        unet (`UNet2DConditionModel`): A Stable Diffusion 2.x UNet (its weights are copied, not shared).
        input_kinds, targets: As in `LegoUNet2DConditionModel`.

    Returns:
        The LEGO UNet (float32, on the CPU, zero prompt embeddings: set them with `set_prompt_embeddings`). With
        every input given the same latent, each target computes exactly what `unet` computes.
    """
    if not isinstance(unet, UNet2DConditionModel):
        raise ValueError(f"`unet` must be a diffusers UNet2DConditionModel, got {type(unet).__name__}.")
    lego = LegoUNet2DConditionModel(_public_config(unet.config), input_kinds=input_kinds, targets=targets)
    last = len(unet.up_blocks) - 1
    replaced = ("conv_in.", "conv_out.", "down_blocks.0.", f"up_blocks.{last}.")
    body = {key: value for key, value in unet.state_dict().items() if not key.startswith(replaced)}
    lego.unet.load_state_dict(body, strict=True)
    for kind in lego.input_kinds:
        lego.conv_ins[kind].load_state_dict(unet.conv_in.state_dict())
    for target in lego.targets:
        lego.conv_outs[target].load_state_dict(unet.conv_out.state_dict())
        lego.first_down_blocks[target].load_state_dict(unet.down_blocks[0].state_dict())
        lego.last_up_blocks[target].load_state_dict(unet.up_blocks[last].state_dict())
    return lego


def load_stable_diffusion_components(
    pretrained_model_name_or_path: str | os.PathLike,
    revision: str | None = None,
    variant: str | None = None,
) -> tuple[LegoUNet2DConditionModel, AutoencoderKL, DDIMScheduler]:
    """The estimator initialised from a Stable Diffusion 2.x model in the diffusers layout (hub id or folder with
    `unet/`, `vae/`, `text_encoder/` and optionally `tokenizer/`), e.g. Stable Diffusion 2.1-base.

    The prompt embeddings of the three targets are computed with its text encoder, which is then dropped; without a
    local `tokenizer/` folder the prompts' ids under SD 2's CLIP tokenizer are used (reference section 1).
    """
    from transformers import CLIPTextModel

    from ..models.loading_official import compute_prompt_embeddings

    source = str(pretrained_model_name_or_path)
    kwargs = {"revision": revision, "variant": variant}
    unet = UNet2DConditionModel.from_pretrained(source, subfolder="unet", **kwargs)
    vae = AutoencoderKL.from_pretrained(source, subfolder="vae", **kwargs)
    text_encoder = CLIPTextModel.from_pretrained(source, subfolder="text_encoder", **kwargs)
    tokenizer_dir = Path(source) / "tokenizer"
    embeddings = compute_prompt_embeddings(text_encoder.eval(), tokenizer_dir if tokenizer_dir.is_dir() else None)
    lego = lego_unet_from_stable_diffusion(unet.float())
    lego.set_prompt_embeddings(embeddings)
    return lego, vae.float(), chord_scheduler()


def load_chord_components(
    checkpoint: str | os.PathLike, base_config: str | os.PathLike | None = None
) -> tuple[LegoUNet2DConditionModel, AutoencoderKL, DDIMScheduler]:
    """The components of a trained Chord model, to fine-tune: a `ChordPipeline.save_pretrained` folder (with
    `model_index.json`; training checkpoints `checkpoint-N` are such folders), or a checkpoint in the official
    layout (`chord_v1.safetensors`, a local file or hub reference; `base_config` as in `from_official_checkpoint`).
    The scheduler is always Chord's."""
    from ..pipelines.chord.pipeline_chord import ChordPipeline

    folder = Path(checkpoint).expanduser()
    if folder.is_dir():
        if not (folder / "model_index.json").is_file():
            raise ValueError(
                f"`chord_checkpoint` {str(folder)!r} is a folder without model_index.json: pass a folder written by "
                "ChordPipeline.save_pretrained (or a training checkpoint-N) or an official .safetensors file."
            )
        pipe = ChordPipeline.from_pretrained(str(folder))
    else:
        pipe = ChordPipeline.from_official_checkpoint(checkpoint, base_config=base_config)
    return pipe.unet.float(), pipe.vae.float(), chord_scheduler()


def read_model_config(model_config: str | os.PathLike | dict) -> dict[str, Any]:
    """`"tiny"` (`TINY_MODEL_CONFIG`), a dict, or a JSON file `{"unet": {...}, "vae": {...}}` of diffusers configs."""
    if isinstance(model_config, dict):
        config = copy.deepcopy(model_config)
    elif str(model_config) == "tiny":
        config = copy.deepcopy(TINY_MODEL_CONFIG)
    else:
        path = Path(model_config).expanduser()
        if not path.is_file():
            raise ValueError(f"`model_config` must be 'tiny' or a JSON file, got {str(model_config)!r}.")
        try:
            config = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as error:
            raise ValueError(f"`model_config` {str(path)!r} is not readable JSON: {error}") from error
    if not isinstance(config, dict) or not all(isinstance(config.get(key), dict) for key in ("unet", "vae")):
        raise ValueError("`model_config` must hold a `unet` and a `vae` config (JSON objects).")
    return config


def random_components(
    model_config: str | os.PathLike | dict = "tiny", seed: int = 0
) -> tuple[LegoUNet2DConditionModel, AutoencoderKL, DDIMScheduler]:
    """A randomly initialised, seeded estimator from configs (`read_model_config`).

    The UNet's LEGO parts are copies, as with `lego_unet_from_stable_diffusion`; the prompt embeddings are distinct
    seeded standard normal tensors (no text encoder). The VAE's encoder is deterministic (the posterior mean is used,
    as always), but a random VAE reconstructs poorly: such a model shows that training runs and learns, not quality.
    """
    config = read_model_config(model_config)
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    unet = lego_unet_from_stable_diffusion(UNet2DConditionModel.from_config(config["unet"]))
    unet.set_prompt_embeddings(
        {target: torch.randn(unet.prompt_embeds.shape[1:], generator=generator) for target in unet.targets}
    )
    torch.manual_seed(seed + 1)
    vae = AutoencoderKL.from_config(config["vae"])
    return unet, vae, chord_scheduler()
