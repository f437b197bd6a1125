"""A small built-in example material, made in code so the package needs no downloaded asset to show what it does.

Glazed ceramic tiles with copper inlays on a 4 x 4 grid: periodic by construction (every pattern has an integer
number of periods across the map), with a height field whose normals are exact, dielectric tiles and mortar,
and metallic inlays with a tinted basecolor.
"""

from __future__ import annotations

import math

import torch

from .physics.height import height_to_normal


def periodic_noise(size: int, frequencies: int = 8, seed: int = 0) -> torch.Tensor:
    """Smooth noise in [0, 1] that tiles: a sum of random sinusoids with integer frequencies, `[size, size]`."""
    generator = torch.Generator().manual_seed(seed)
    coords = torch.arange(size, dtype=torch.float64) / size * 2 * math.pi
    rows, cols = torch.meshgrid(coords, coords, indexing="ij")
    noise = torch.zeros(size, size, dtype=torch.float64)
    for _ in range(frequencies):
        fr, fc = torch.randint(-6, 7, (2,), generator=generator).tolist()
        phase = torch.rand((), generator=generator, dtype=torch.float64) * 2 * math.pi
        amplitude = 1.0 / max(1.0, math.hypot(fr, fc))
        noise += amplitude * torch.cos(fr * rows + fc * cols + phase)
    noise = (noise - noise.min()) / (noise.max() - noise.min()).clamp(min=1e-12)
    return noise.float()


def example_maps(size: int = 256, tiles: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    """The example's maps as `[C, H, W]` tensors in [0, 1]: basecolor (sRGB), normal (DirectX), height,
    roughness, metalness."""
    if not isinstance(size, int) or size < 16 or size % tiles:
        raise ValueError(f"`size` must be an integer >= 16 and a multiple of `tiles` ({tiles}), got {size!r}.")
    generator = torch.Generator().manual_seed(seed)
    cell = size // tiles
    # Shifted by half a tile, so the wrap-around runs through tile centres and the tiled preview shows it.
    pixel = torch.arange(size) + cell // 2
    local = (pixel % cell).float() / cell  # position inside a tile, [0, 1)
    tile_index = (pixel // cell) % tiles
    u, v = torch.meshgrid(local, local, indexing="ij")
    ti, tj = torch.meshgrid(tile_index, tile_index, indexing="ij")
    # Tiles are raised squares with rounded bevels; mortar is the groove between them.
    edge = torch.minimum(torch.minimum(u, 1 - u), torch.minimum(v, 1 - v))
    tile_mask = (edge / 0.08).clamp(0, 1)
    tile_mask = tile_mask * tile_mask * (3 - 2 * tile_mask)  # smoothstep bevel
    # Copper inlay: a round boss in the tiles of one checkerboard colour.
    radius = torch.sqrt((u - 0.5) ** 2 + (v - 0.5) ** 2)
    inlay = ((ti + tj) % 2 == 0).float() * (0.16 - radius).clamp(0, 0.02) / 0.02
    grain = periodic_noise(size, seed=seed)
    height = 0.55 * tile_mask + 0.25 * inlay + 0.06 * grain

    hues = torch.rand(tiles, tiles, 3, generator=generator) * 0.25
    glaze = torch.tensor([0.18, 0.42, 0.55]) + hues  # teal-blue glaze with per-tile variation
    tile_color = glaze[ti, tj].permute(2, 0, 1) * (0.85 + 0.3 * grain)
    mortar = torch.tensor([0.55, 0.52, 0.47]).view(3, 1, 1) * (0.8 + 0.4 * grain)
    copper = torch.tensor([0.95, 0.64, 0.54]).view(3, 1, 1)
    basecolor = tile_mask * tile_color + (1 - tile_mask) * mortar
    basecolor = (1 - inlay) * basecolor + inlay * copper
    roughness = tile_mask * (0.18 + 0.15 * grain) + (1 - tile_mask) * 0.85
    roughness = (1 - inlay) * roughness + inlay * 0.35
    normal = height_to_normal(height[None, None], strength=size / 24)[0]
    return {
        "basecolor": basecolor.clamp(0, 1),
        "normal": normal,
        "height": ((height - height.min()) / (height.max() - height.min()))[None],
        "roughness": roughness.clamp(0, 1)[None],
        "metalness": (inlay > 0.5).float()[None],
    }
