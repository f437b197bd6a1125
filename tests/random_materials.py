"""A random material for the I/O tests (maps of uniform noise, seeded)."""

from __future__ import annotations

import torch

from chord_pipeline.materials import Material


def random_material(
    size: tuple[int, int], seed: int = 0, ambient_occlusion: bool = True, quantized: bool = False, **kwargs
) -> Material:
    """A random `size` material; `quantized` puts every map on the codes its saved file can represent exactly."""
    height, width = size
    g = torch.Generator().manual_seed(seed)
    maps = {
        "basecolor": torch.rand(3, height, width, generator=g),
        "normal": torch.rand(3, height, width, generator=g),
        "height": torch.rand(1, height, width, generator=g),
        "roughness": torch.rand(1, height, width, generator=g),
        "metalness": torch.rand(1, height, width, generator=g),
    }
    if ambient_occlusion:
        maps["ambient_occlusion"] = torch.rand(1, height, width, generator=g)
    if quantized:
        for name, tensor in maps.items():
            levels = 65535 if name in ("height", "normal") else 255
            maps[name] = torch.round(tensor * levels) / levels
    return Material(**maps, **kwargs)
