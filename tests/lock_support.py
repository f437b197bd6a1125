"""Reading the locked dependency sets (constraints/<set>.txt) for the tests."""

from __future__ import annotations

import re
from pathlib import Path

from packaging.markers import Marker
from packaging.utils import canonicalize_name
from packaging.version import Version

# One platform of each of the three the locks are resolved for, at the oldest and a newer Python.
PLATFORMS = [
    {"sys_platform": sys_platform, "platform_system": system, "platform_machine": machine, "os_name": os_name}
    for sys_platform, system, machine, os_name in (
        ("linux", "Linux", "x86_64", "posix"),
        ("darwin", "Darwin", "arm64", "posix"),
        ("win32", "Windows", "AMD64", "nt"),
    )
]
PYTHONS = ["3.10", "3.11", "3.12"]

_PIN = re.compile(r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)==(?P<version>[^\s;\\]+)\s*(?:;\s*(?P<marker>[^\\#]+?))?\s*$")


def read_lock(path: Path) -> list[tuple[str, Version, Marker | None]]:
    """The pins of a lock: (canonical name, version, marker or None), in file order."""
    pins = []
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        match = _PIN.match(line)
        assert match, f"{path.name}: not an exact pin: {line!r}"
        marker = Marker(match["marker"]) if match["marker"] else None
        pins.append((canonicalize_name(match["name"]), Version(match["version"]), marker))
    return pins


def locked_versions(path: Path, environment: dict[str, str]) -> dict[str, Version]:
    """The version the lock gives each package in one environment (markers evaluated)."""
    chosen: dict[str, Version] = {}
    for name, version, marker in read_lock(path):
        if marker is None or marker.evaluate(environment):
            assert name not in chosen, f"{path.name}: two pins of {name} apply to {environment}"
            chosen[name] = version
    return chosen
