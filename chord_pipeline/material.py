"""The names `chord_pipeline.material` has always offered, now defined in `chord_pipeline.materials` (the
container, its folder format, its exports) and `chord_pipeline.utils.files` (`publish_folder`). New code imports
from there."""

from __future__ import annotations

from .materials import *  # noqa: F403  (this module is `chord_pipeline.materials` under its old name)
from .materials import __all__ as _MATERIALS_ALL
from .utils.files import publish_folder

__all__ = [*_MATERIALS_ALL, "publish_folder"]
