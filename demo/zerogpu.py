"""ZeroGPU, the shared GPUs of free Hugging Face Spaces: a job gets a GPU only while a function decorated with
`spaces.GPU` runs, and models must be loaded, and moved to `"cuda"`, when the app starts (outside those
functions), because each job runs in a worker that does not keep what it loaded.

`gpu_job` wraps a tab's work with `spaces.GPU` when the `spaces` package is importable (it is preinstalled on
Spaces) and returns it unchanged elsewhere; `on_zerogpu` says whether this is ZeroGPU hardware (Spaces set
`SPACES_ZERO_GPU`), so the app preloads its models there (`ModelManager.preload`).
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from types import ModuleType
from typing import TypeVar

F = TypeVar("F", bound=Callable)

# The longest a job may hold a ZeroGPU GPU, in seconds (ZeroGPU's default is 60; SDXL at 1024 px and the chain take
# longer on a cold worker).
GPU_DURATION = 120


def spaces_module() -> ModuleType | None:
    """The `spaces` package when it is importable, else `None`."""
    try:
        return importlib.import_module("spaces")
    except ImportError:
        return None


def on_zerogpu() -> bool:
    """Whether the app runs on ZeroGPU hardware (the `spaces` package is there and `SPACES_ZERO_GPU` is set)."""
    return bool(os.environ.get("SPACES_ZERO_GPU")) and spaces_module() is not None


def gpu_job(function: F, duration: int = GPU_DURATION) -> F:
    """`function` under `spaces.GPU(duration=duration)` when `spaces` is importable; `function` itself otherwise."""
    spaces = spaces_module()
    if spaces is None:
        return function
    return spaces.GPU(duration=duration)(function)
