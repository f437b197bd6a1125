"""Deprecated: the Fourier-domain Gaussian blur moved to `chord_pipeline.utils.image_ops.gaussian_blur`.

This module only re-exports it, so `from chord_pipeline.utils.filters import gaussian_blur` keeps working.
"""

from __future__ import annotations

import warnings

from .image_ops import gaussian_blur

__all__ = ["gaussian_blur"]

warnings.warn(
    "`chord_pipeline.utils.filters` is deprecated; import `gaussian_blur` from `chord_pipeline.utils.image_ops`.",
    DeprecationWarning,
    stacklevel=2,
)
