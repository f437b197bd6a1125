"""The tiny SDXL builder of the test modules, re-exported from `chord_pipeline.utils.tiny_models` (its home since
the notebooks and docs use it too). Import it from a test module: `from sdxl_tiny import tiny_sdxl, ...`."""

from chord_pipeline.utils.tiny_models import LATENT, SIZE, VAE_SCALE, tiny_controlnet, tiny_sdxl, write_tiny_tokenizer

__all__ = ["LATENT", "SIZE", "VAE_SCALE", "tiny_controlnet", "tiny_sdxl", "write_tiny_tokenizer"]
