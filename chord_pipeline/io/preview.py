"""Deprecated alias of `chord_pipeline.utils.preview` (tiled previews and seam scores are tensor operations, not
file codecs)."""

from __future__ import annotations

import warnings

from ..utils.preview import seam_score, tile_preview

__all__ = ["seam_score", "tile_preview"]

warnings.warn(
    "`chord_pipeline.io.preview` is deprecated; import `seam_score` and `tile_preview` from "
    "`chord_pipeline.utils.preview` (or `chord_pipeline`).",
    DeprecationWarning,
    stacklevel=2,
)
