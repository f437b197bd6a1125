from .image_processor import ChordImageProcessor
from .pipeline_chord import ChordPipeline, ChordPipelineOutput, MaterialEstimator

__all__ = ["ChordImageProcessor", "ChordPipeline", "ChordPipelineOutput", "MaterialEstimator"]
