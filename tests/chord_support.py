"""The tiny random Chord pipeline the tests build (the training's tiny model: total stride 4), in one place."""

from __future__ import annotations

import torch

from chord_pipeline.pipelines.chord import ChordPipeline
from chord_pipeline.training.initialization import random_components


def tiny_chord(padding: str = "seamless", dtype: torch.dtype = torch.float32) -> ChordPipeline:
    """A tiny `ChordPipeline` with seeded random weights, in eval mode, progress bars off."""
    unet, vae, scheduler = random_components("tiny", seed=0)
    pipe = ChordPipeline(unet=unet.eval(), vae=vae.eval(), scheduler=scheduler, padding=padding).to(dtype)
    pipe.set_progress_bar_config(disable=True)
    return pipe
