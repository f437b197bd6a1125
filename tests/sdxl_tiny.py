"""Tiny, seeded SDXL components built in code, for offline tests of the generation pipelines.

A two-level SDXL UNet (`text_time` added embeddings), two tiny CLIP text encoders, a two-level VAE (scale factor 2)
with a deterministic encoder, a deterministic Euler scheduler, and a CLIP tokenizer with a byte-level vocab and no
merges written to a folder. Import it from a test module (`from sdxl_tiny import tiny_sdxl, write_tiny_tokenizer`).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from diffusers import AutoencoderKL, EulerDiscreteScheduler, StableDiffusionXLPipeline, UNet2DConditionModel
from transformers import CLIPTextConfig, CLIPTextModel, CLIPTextModelWithProjection, CLIPTokenizer

__all__ = ["SIZE", "VAE_SCALE", "LATENT", "tiny_sdxl", "write_tiny_tokenizer"]

SIZE = 32
VAE_SCALE = 2  # two VAE levels
LATENT = SIZE // VAE_SCALE


def _byte_table() -> list[str]:
    """The printable character byte-level BPE uses for each byte 0..255 (CLIP reads its vocab through it)."""
    printable = set(range(ord("!"), ord("~") + 1)) | set(range(0xA1, 0xAD)) | set(range(0xAE, 0x100))
    table, extra = [], 0
    for byte in range(256):
        if byte in printable:
            table.append(chr(byte))
        else:
            table.append(chr(256 + extra))
            extra += 1
    return table


def write_tiny_tokenizer(folder: str | Path) -> Path:
    """Writes `vocab.json` (every byte, alone and word-final, plus the two special tokens) and an empty
    `merges.txt` into `folder`; returns the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    characters = _byte_table()
    tokens = characters + [c + "</w>" for c in characters] + ["<|startoftext|>", "<|endoftext|>"]
    (folder / "vocab.json").write_text(json.dumps({token: i for i, token in enumerate(tokens)}))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    return folder


def tiny_sdxl(tokenizer_dir: str | Path, size: int = SIZE) -> StableDiffusionXLPipeline:
    """A seeded `StableDiffusionXLPipeline` of tiny random components (progress bar off)."""
    tokenizer_dir = Path(tokenizer_dir)
    tokenizer = CLIPTokenizer(
        str(tokenizer_dir / "vocab.json"), str(tokenizer_dir / "merges.txt"), model_max_length=77
    )
    torch.manual_seed(0)
    unet = UNet2DConditionModel(
        sample_size=size // VAE_SCALE,
        in_channels=4,
        out_channels=4,
        block_out_channels=(32, 64),
        layers_per_block=1,
        down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"),
        attention_head_dim=(2, 4),
        use_linear_projection=True,
        transformer_layers_per_block=(1, 1),
        addition_embed_type="text_time",
        addition_time_embed_dim=8,
        projection_class_embeddings_input_dim=80,  # 6 time ids x 8 + the second encoder's pooled output (32)
        cross_attention_dim=64,
        norm_num_groups=8,
    ).eval()
    torch.manual_seed(0)
    vae = AutoencoderKL(
        in_channels=3,
        out_channels=3,
        down_block_types=("DownEncoderBlock2D",) * 2,
        up_block_types=("UpDecoderBlock2D",) * 2,
        block_out_channels=(16, 32),
        layers_per_block=1,
        latent_channels=4,
        norm_num_groups=8,
        sample_size=size,
        force_upcast=False,
    ).eval()
    # Deterministic encoding: the log-variance at its clamp (-30) makes a sampled latent its mean.
    with torch.no_grad():
        vae.quant_conv.weight[4:] = 0
        vae.quant_conv.bias[4:] = -30.0
    config = CLIPTextConfig(
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        pad_token_id=tokenizer.pad_token_id,
        hidden_size=32,
        intermediate_size=37,
        num_attention_heads=4,
        num_hidden_layers=2,
        vocab_size=len(tokenizer),
        projection_dim=32,
        max_position_embeddings=77,
        hidden_act="gelu",
    )
    torch.manual_seed(0)
    text_encoder = CLIPTextModel(config).eval()
    torch.manual_seed(1)
    text_encoder_2 = CLIPTextModelWithProjection(config).eval()
    scheduler = EulerDiscreteScheduler(
        beta_start=0.00085, beta_end=0.012, beta_schedule="scaled_linear", timestep_spacing="leading", steps_offset=1
    )
    pipeline = StableDiffusionXLPipeline(
        vae=vae,
        text_encoder=text_encoder,
        text_encoder_2=text_encoder_2,
        tokenizer=tokenizer,
        tokenizer_2=tokenizer,
        unet=unet,
        scheduler=scheduler,
    )
    pipeline.set_progress_bar_config(disable=True)
    return pipeline
