from .estimator import ClassicChordEstimator, ClassicSettings

__all__ = ["ClassicChordEstimator", "ClassicSettings"]
