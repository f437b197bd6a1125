"""Architecture facts of the published Chord v1 checkpoint, carried by the package so that converting
`chord_v1.safetensors` needs no other download.

Chord v1 is built on Stable Diffusion 2.1-base: its UNet body, VAE and CLIP text encoder have exactly these
architectures (the official state dict has 1,882 tensors, 1.38 B parameters). The scheduler is the single-step
DDIM v-prediction at t = T with a zero-terminal-SNR schedule (reference section 3): trailing timestep spacing,
rescaled betas, scaled-linear betas 0.00085..0.012.
"""

from __future__ import annotations

from ..maps import CHAIN_STEPS, SD2_PROMPT_TOKEN_IDS, TARGET_PROMPTS

__all__ = [
    "CHAIN_STEPS",
    "CHORD_CHECKPOINT_FILENAME",
    "CHORD_HUB_REPO",
    "CHORD_SCHEDULER_CONFIG",
    "PROMPT_LENGTH",
    "SD21_BASE_TEXT_ENCODER_CONFIG",
    "SD21_BASE_UNET_CONFIG",
    "SD21_BASE_VAE_CONFIG",
    "SD2_PAD_TOKEN_ID",
    "SD2_PROMPT_TOKEN_IDS",
    "TARGET_PROMPTS",
]

SD21_BASE_UNET_CONFIG: dict = {
    "act_fn": "silu",
    "attention_head_dim": [5, 10, 20, 20],
    "block_out_channels": [320, 640, 1280, 1280],
    "center_input_sample": False,
    "cross_attention_dim": 1024,
    "down_block_types": ["CrossAttnDownBlock2D", "CrossAttnDownBlock2D", "CrossAttnDownBlock2D", "DownBlock2D"],
    "downsample_padding": 1,
    "dual_cross_attention": False,
    "flip_sin_to_cos": True,
    "freq_shift": 0,
    "in_channels": 4,
    "layers_per_block": 2,
    "mid_block_scale_factor": 1,
    "norm_eps": 1e-05,
    "norm_num_groups": 32,
    "only_cross_attention": False,
    "out_channels": 4,
    "sample_size": 64,
    "up_block_types": ["UpBlock2D", "CrossAttnUpBlock2D", "CrossAttnUpBlock2D", "CrossAttnUpBlock2D"],
    "use_linear_projection": True,
}

SD21_BASE_VAE_CONFIG: dict = {
    "act_fn": "silu",
    "block_out_channels": [128, 256, 512, 512],
    "down_block_types": ["DownEncoderBlock2D"] * 4,
    "in_channels": 3,
    "latent_channels": 4,
    "layers_per_block": 2,
    "norm_num_groups": 32,
    "out_channels": 3,
    "sample_size": 768,
    "up_block_types": ["UpDecoderBlock2D"] * 4,
    "scaling_factor": 0.18215,
}

SD21_BASE_TEXT_ENCODER_CONFIG: dict = {
    "architectures": ["CLIPTextModel"],
    "attention_dropout": 0.0,
    "bos_token_id": 0,
    "dropout": 0.0,
    "eos_token_id": 2,
    "hidden_act": "gelu",
    "hidden_size": 1024,
    "initializer_factor": 1.0,
    "initializer_range": 0.02,
    "intermediate_size": 4096,
    "layer_norm_eps": 1e-05,
    "max_position_embeddings": 77,
    "model_type": "clip_text_model",
    "num_attention_heads": 16,
    "num_hidden_layers": 23,
    "pad_token_id": 1,
    "projection_dim": 512,
    "vocab_size": 49408,
}

CHORD_SCHEDULER_CONFIG: dict = {
    "num_train_timesteps": 1000,
    "beta_start": 0.00085,
    "beta_end": 0.012,
    "beta_schedule": "scaled_linear",
    "prediction_type": "v_prediction",
    "timestep_spacing": "trailing",
    "rescale_betas_zero_snr": True,
    "clip_sample": False,
    "set_alpha_to_one": False,
    "steps_offset": 0,
}

# The target prompts, their SD 2 token ids and the chain's steps are stated once, in `chord_pipeline.maps`
# (`TARGET_PROPERTIES`); the tokenizer's padding is stated here: 77 tokens, padded with id 0 (reference section 1).
SD2_PAD_TOKEN_ID = 0
PROMPT_LENGTH = 77

CHORD_HUB_REPO = "Ubisoft/ubisoft-laforge-chord"
CHORD_CHECKPOINT_FILENAME = "chord_v1.safetensors"
