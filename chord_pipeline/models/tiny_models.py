"""Tiny, seeded SDXL components built in code: for tests, docs and notebooks that must run offline in seconds.

Everything here has **random weights**: the pipelines it builds run every step of the real ones (text encoding with
two CLIP encoders, the SDXL UNet with `text_time` added embeddings, Euler sampling with classifier-free guidance,
VAE encoding and decoding, ControlNet residuals), so they exercise the plumbing, the shapes and the seamless switch,
but what they draw is structured noise, not a texture. Nothing is downloaded: the CLIP tokenizer is written to a
folder from a byte-level vocab with no merges (every byte is a token), which `CLIPTokenizer` reads offline.

- `tiny_sdxl()`: a `StableDiffusionXLPipeline` with a two-level UNet, two tiny CLIP text encoders, a two-level VAE
  (scale factor `VAE_SCALE` = 2, with a deterministic encoder) and a deterministic Euler scheduler. It takes any
  size that is a multiple of 4 (`SIZE` = 32 is the size the test suite uses).
- `tiny_controlnet(unet)`: a ControlNet made from that UNet, with random (not zero) output convolutions, so its
  condition visibly changes the result.
- `attach_tiny_ip_adapter(pipeline)`: a random IP-Adapter (and a tiny CLIP image encoder) loaded into an SDXL
  pipeline with diffusers' own loader, as `load_ip_adapter` would load the real one.
- `write_tiny_tokenizer(folder)`: the tokenizer files alone.

```py
>>> from chord_pipeline.pipelines.generation import ChordMaterialGenerator
>>> from chord_pipeline.models.tiny_models import tiny_sdxl
>>> generator = ChordMaterialGenerator(tiny_sdxl())
>>> result = generator("oak planks", height=64, width=64, num_inference_steps=2, seed=0)  # random-weight plumbing
```
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import torch
from diffusers import (
    AutoencoderKL,
    ControlNetModel,
    EulerDiscreteScheduler,
    StableDiffusionXLPipeline,
    UNet2DConditionModel,
)
from transformers import CLIPTextConfig, CLIPTextModel, CLIPTextModelWithProjection, CLIPTokenizer

__all__ = ["LATENT", "SIZE", "VAE_SCALE", "tiny_controlnet", "tiny_sdxl", "write_tiny_tokenizer"]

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


def write_tiny_tokenizer(folder: str | os.PathLike) -> Path:
    """Writes a CLIP tokenizer's files into `folder` (created if missing) and returns the folder.

    `vocab.json` holds every byte, alone and word-final, plus the two special tokens; `merges.txt` is empty, so
    every byte of a prompt is one token.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    characters = _byte_table()
    tokens = characters + [c + "</w>" for c in characters] + ["<|startoftext|>", "<|endoftext|>"]
    (folder / "vocab.json").write_text(json.dumps({token: i for i, token in enumerate(tokens)}))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    return folder


def _tokenizer(folder: Path) -> CLIPTokenizer:
    return CLIPTokenizer(str(folder / "vocab.json"), str(folder / "merges.txt"), model_max_length=77)


def tiny_sdxl(tokenizer_dir: str | os.PathLike | None = None, size: int = SIZE) -> StableDiffusionXLPipeline:
    """A seeded `StableDiffusionXLPipeline` of tiny random components (progress bar off).

    Args:
        tokenizer_dir: A folder written by `write_tiny_tokenizer`; by default the tokenizer is written to a
            temporary folder that is removed once it is read.
        size: The UNet's configured sample size in pixels (diffusers' default height and width); the pipeline
            runs at any multiple of 4.

    Returns:
        The pipeline, on the CPU in float32, the same weights for the same arguments.
    """
    if tokenizer_dir is None:
        with tempfile.TemporaryDirectory(prefix="chord_tiny_tokenizer_") as folder:
            tokenizer = _tokenizer(write_tiny_tokenizer(folder))
    else:
        tokenizer = _tokenizer(Path(tokenizer_dir))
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


def tiny_controlnet(unet: UNet2DConditionModel, seed: int = 0, scale: float = 0.2) -> ControlNetModel:
    """A ControlNet for a tiny SDXL UNet (`tiny_sdxl().unet`), with random output convolutions.

    `ControlNetModel.from_unet` copies the UNet's encoder and zero-initialises the convolutions that feed the
    residuals back (a trained ControlNet learns them), so as made it has no effect at all. Here those convolutions
    get seeded random weights of standard deviation `scale`, so the condition changes the output: still random
    weights, a plumbing demo, not a ControlNet that follows anything.

    Args:
        unet: The UNet to build from (its configuration and encoder weights).
        seed: Seed of the random output convolutions.
        scale: Their standard deviation.

    Returns:
        The ControlNet (eval mode, CPU, float32); its condition embedding downsamples by 2, the tiny VAE's factor.
    """
    controlnet = ControlNetModel.from_unet(unet, conditioning_embedding_out_channels=(8, 16)).eval()
    generator = torch.Generator().manual_seed(seed)
    zero_convs = [controlnet.controlnet_cond_embedding.conv_out, *controlnet.controlnet_down_blocks]
    zero_convs.append(controlnet.controlnet_mid_block)
    with torch.no_grad():
        for conv in zero_convs:
            conv.weight.copy_(torch.randn(conv.weight.shape, generator=generator) * scale)
    return controlnet


def attach_tiny_ip_adapter(pipeline: StableDiffusionXLPipeline, seed: int = 3, embed_dim: int = 16) -> None:
    """Loads a random IP-Adapter into `pipeline` with diffusers' loader: a tiny CLIP image encoder (registered as
    the pipeline's `image_encoder` and `feature_extractor`), an image projection to 4 tokens, and `to_k_ip` /
    `to_v_ip` for every cross-attention layer (numbered 1, 3, 5, ... in processor order, the layout the loader
    reads)."""
    from transformers import CLIPImageProcessor, CLIPVisionConfig, CLIPVisionModelWithProjection

    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    encoder = CLIPVisionModelWithProjection(
        CLIPVisionConfig(
            hidden_size=16,
            intermediate_size=32,
            num_hidden_layers=1,
            num_attention_heads=2,
            image_size=32,
            patch_size=8,
            projection_dim=embed_dim,
        )
    ).eval()
    pipeline.register_modules(
        image_encoder=encoder, feature_extractor=CLIPImageProcessor(size={"shortest_edge": 32}, crop_size=32)
    )
    unet = pipeline.unet
    cross = unet.config.cross_attention_dim

    def rand(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=generator) * 0.2

    image_proj = {"proj.weight": rand(4 * cross, embed_dim), "proj.bias": rand(4 * cross)}
    image_proj |= {"norm.weight": torch.ones(cross), "norm.bias": torch.zeros(cross)}
    layers, key = {}, 1
    for name in unet.attn_processors:
        if name.endswith("attn2.processor"):
            hidden = unet.get_submodule(name.removesuffix(".processor")).to_k.out_features
            layers[f"{key}.to_k_ip.weight"] = rand(hidden, cross)
            layers[f"{key}.to_v_ip.weight"] = rand(hidden, cross)
            key += 2
    state = {"image_proj": image_proj, "ip_adapter": layers}
    pipeline.load_ip_adapter(state, subfolder="", weight_name="", image_encoder_folder=None)
