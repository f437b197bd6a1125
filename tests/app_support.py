"""Builders for the app tests: settings in a temporary folder, the classic estimator, tiny SDXL components.

Import from a test module after `pytest.importorskip("gradio")` (the compat environment has no gradio).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from chord_pipeline.io.images import save_image
from chord_pipeline.pipelines.generation import ChordMaterialGenerator
from chord_pipeline.utils.tiny_models import SIZE, tiny_controlnet, tiny_sdxl, write_tiny_tokenizer
from demo.context import AppContext
from demo.models import ModelManager
from demo.settings import Settings


def app_settings(root: Path, **overrides) -> Settings:
    """Offline settings for tests: classic estimator, tiny sizes, everything under `root`."""
    values = dict(
        workdir=root / "app",
        estimator="classic",
        allow_downloads=False,
        processing_resolution=0,
        generation_size=SIZE,
        generation_steps=2,
        max_resolution=256,
    )
    values.update(overrides)
    return Settings.from_env({}, **values)


def classic_context(root: Path, **overrides) -> AppContext:
    """An app context with no generator (the generation tabs must explain what they need)."""
    return AppContext.create(app_settings(root, **overrides), extra_roots=(root / "uploads",))


def tiny_context(root: Path, **overrides) -> AppContext:
    """An app context whose generator is tiny random SDXL components (plus a tiny ControlNet per kind)."""
    settings = app_settings(root, **overrides)
    base = tiny_sdxl(write_tiny_tokenizer(root / "tokenizer"))
    controlnet = tiny_controlnet(base.unet)
    manager = ModelManager(
        settings,
        generator=ChordMaterialGenerator(base),
        controlnets={kind: controlnet for kind in settings.controlnets},
    )
    return AppContext.create(settings, manager, extra_roots=(root / "uploads",))


def upload(root: Path, name: str, image: torch.Tensor) -> str:
    """Writes `[3, H, W]` into the uploads folder the test contexts may read, and returns its path."""
    return str(save_image(root / "uploads" / name, image))


def texture(size: int = SIZE, seed: int = 0) -> torch.Tensor:
    """A smooth random `[3, size, size]` texture in [0, 1]."""
    noise = torch.rand(1, 3, size // 4, size // 4, generator=torch.Generator().manual_seed(seed))
    return torch.nn.functional.interpolate(noise, size=(size, size), mode="bilinear")[0]


def editor_value(image: torch.Tensor, box: tuple[int, int, int, int] | None) -> dict:
    """An `ImageEditor` value (numpy, RGBA) with the texture as background and a painted box (r0, r1, c0, c1)."""
    height, width = image.shape[-2:]
    background = np.concatenate(
        [(image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8), np.full((height, width, 1), 255, np.uint8)],
        axis=-1,
    )
    layer = np.zeros((height, width, 4), np.uint8)
    if box is not None:
        r0, r1, c0, c1 = box
        layer[r0:r1, c0:c1] = (255, 0, 102, 255)
    return {"background": background, "layers": [layer], "composite": background}
