"""File codecs: images read and written as `[1, C, H, W]` float32 tensors (`chord_pipeline.io.images`)."""

from __future__ import annotations

from .images import IMAGE_EXTENSIONS, encode_image, load_image, save_image, to_pil

__all__ = ["IMAGE_EXTENSIONS", "encode_image", "load_image", "save_image", "to_pil"]
