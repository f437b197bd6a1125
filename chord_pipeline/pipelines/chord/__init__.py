from .image_processor import ChordImageProcessor
from .pipeline_chord import ChordPipeline, ChordPipelineOutput

__all__ = ["ChordImageProcessor", "ChordPipeline", "ChordPipelineOutput"]
