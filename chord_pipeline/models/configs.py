"""Architecture facts of the published Chord v1 checkpoint, carried by the package so that converting
`chord_v1.safetensors` needs no other download.

Chord v1 is built on Stable Diffusion 2.1-base: its UNet body, VAE and CLIP text encoder have exactly these
architectures (the official state dict has 1,882 tensors, 1.38 B parameters). The scheduler is the single-step
DDIM v-prediction at t = T with a zero-terminal-SNR schedule (reference section 3): trailing timestep spacing,
rescaled betas, scaled-linear betas 0.00085..0.012.
"""

from __future__ import annotations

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

# The three prompts, one per target, and their ids under SD 2's CLIP tokenizer (reference section 1); padded to
# 77 tokens with id 0.
TARGET_PROMPTS: dict[str, str] = {
    "basecolor": "Basecolor",
    "normal": "Normal",
    "rou_met": "Roughness and Metallic",
}
SD2_PROMPT_TOKEN_IDS: dict[str, tuple[int, ...]] = {
    "basecolor": (49406, 2776, 3140, 49407),
    "normal": (49406, 5967, 49407),
    "rou_met": (49406, 11699, 1294, 537, 17257, 49407),
}
SD2_PAD_TOKEN_ID = 0
PROMPT_LENGTH = 77

# Chain steps: target, input kinds (reference section 3).
CHAIN_STEPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("basecolor", ("render",)),
    ("normal", ("render", "approxIrr")),
    ("rou_met", ("render", "approxRM")),
)

CHORD_HUB_REPO = "Ubisoft/ubisoft-laforge-chord"
CHORD_CHECKPOINT_FILENAME = "chord_v1.safetensors"
