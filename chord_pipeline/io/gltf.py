"""Deprecated alias of `chord_pipeline.materials.gltf`: exports work on a `Material`, so they live in the
materials layer above the file codecs of `chord_pipeline.io`."""

from __future__ import annotations

import warnings

from ..materials.gltf import EXTRAS_KEY, MESHES, export_glb, load_glb

__all__ = ["EXTRAS_KEY", "MESHES", "export_glb", "load_glb"]

warnings.warn(
    "`chord_pipeline.io.gltf` is deprecated; import from `chord_pipeline.materials.gltf` (or "
    "`chord_pipeline.materials`).",
    DeprecationWarning,
    stacklevel=2,
)
