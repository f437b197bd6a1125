from .estimator import MAP_NOTES, ClassicChordEstimator, ClassicSettings

__all__ = ["MAP_NOTES", "ClassicChordEstimator", "ClassicSettings"]
