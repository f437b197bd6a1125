"""The Chord pipeline, and what every material estimator shares with it.

`ChordPipeline` imports diffusers and transformers (seconds), so it is imported on first access; the output, the
estimator protocol and the image processor are not, so that the classic estimator (and `chord estimate --estimator
classic`) never imports them.
"""

from .estimation import ChordPipelineOutput, MaterialEstimator
from .image_processor import ChordImageProcessor

__all__ = ["ChordImageProcessor", "ChordPipeline", "ChordPipelineOutput", "MaterialEstimator"]


def __getattr__(name: str):
    if name == "ChordPipeline":
        from .pipeline_chord import ChordPipeline

        return ChordPipeline
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
