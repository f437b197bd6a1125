"""The library's version, as recorded by the installed distribution's metadata (`pyproject.toml` at install time).

Everything that records the version (material.json, glb files, run metadata) imports `__version__` from here.
"""

from __future__ import annotations

from importlib import metadata

__all__ = ["DISTRIBUTION_NAME", "UNKNOWN_VERSION", "__version__", "installed_version"]

DISTRIBUTION_NAME = "chord-pipeline"
# Reported when the package is imported from a source tree that was never installed (`pip install -e .` fixes it):
# a valid PEP 440 version that sorts below every release and says plainly that the real one is unknown.
UNKNOWN_VERSION = "0+unknown"


def installed_version(distribution: str = DISTRIBUTION_NAME) -> str:
    """The version of an installed distribution, or `UNKNOWN_VERSION` when it is not installed.

    Args:
        distribution: The distribution's name as installed (`pip show` spelling).

    Returns:
        Its version string, e.g. `"0.1.0.dev0"`.
    """
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return UNKNOWN_VERSION


__version__ = installed_version()
