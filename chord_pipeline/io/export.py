"""Deprecated alias of `chord_pipeline.materials.export`: exports work on a `Material`, so they live in the
materials layer above the file codecs of `chord_pipeline.io`."""

from __future__ import annotations

import warnings

from ..materials.export import EXPORT_PROFILES, TEXTURE_BUILDERS, export_material, zip_material

__all__ = ["EXPORT_PROFILES", "TEXTURE_BUILDERS", "export_material", "zip_material"]

warnings.warn(
    "`chord_pipeline.io.export` is deprecated; import from `chord_pipeline.materials.export` (or "
    "`chord_pipeline.materials`).",
    DeprecationWarning,
    stacklevel=2,
)
