"""The locked dependency sets (constraints/<set>.txt): complete, inside the pyproject's ranges, and what is installed.

`make lock` writes them from the pyproject and constraints/<set>.in; `make test` and `make test-compat` install from
them and set `CHORD_LOCK`, so the suite checks that the environment it runs in is the lock's.
"""

from __future__ import annotations

import os
from importlib import metadata
from pathlib import Path

import pytest
from lock_support import PLATFORMS, PYTHONS, locked_versions
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

REPO_ROOT = Path(__file__).resolve().parents[1]
CONSTRAINTS = REPO_ROOT / "constraints"
# The extras each set is resolved with (the Makefile's LOCK_EXTRAS_<set>).
LOCK_EXTRAS = {"default": ("dev", "app", "notebooks"), "transformers4": ("dev",)}
# Installed by venv and the build, never pinned by a lock.
UNLOCKED = {"pip", "setuptools", "wheel", "chord-pipeline"}


def _environment(python: str, platform: dict[str, str]) -> dict[str, str]:
    return {"python_version": python, "python_full_version": f"{python}.0", **platform, "extra": ""}


def _project() -> dict:
    return tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]


def _requirements_of(lock_set: str) -> list[Requirement]:
    project = _project()
    found = [Requirement(r) for r in project["dependencies"]]
    for extra in LOCK_EXTRAS[lock_set]:
        found += [Requirement(r) for r in project["optional-dependencies"][extra]]
    found += [Requirement(r) for r in _constraint_lines(CONSTRAINTS / f"{lock_set}.in")]
    return found


def _constraint_lines(path: Path) -> list[str]:
    return [line.strip() for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]


def test_every_set_has_its_input_and_its_lock():
    assert sorted(p.stem for p in CONSTRAINTS.glob("*.in")) == sorted(LOCK_EXTRAS)
    assert sorted(p.stem for p in CONSTRAINTS.glob("*.txt")) == sorted(LOCK_EXTRAS)


@pytest.mark.parametrize("lock_set", sorted(LOCK_EXTRAS))
@pytest.mark.parametrize("python", PYTHONS)
@pytest.mark.parametrize("platform", PLATFORMS, ids=lambda p: p["sys_platform"])
def test_lock_pins_every_requirement_within_its_range(lock_set, python, platform):
    environment = _environment(python, platform)
    versions = locked_versions(CONSTRAINTS / f"{lock_set}.txt", environment)
    for requirement in _requirements_of(lock_set):
        if requirement.marker is not None and not requirement.marker.evaluate(environment):
            continue
        name = canonicalize_name(requirement.name)
        assert name in versions, f"{lock_set}.txt does not pin {name} for Python {python} on {platform}"
        assert requirement.specifier.contains(versions[name], prereleases=True), (
            f"{lock_set}.txt pins {name}=={versions[name]}, outside {requirement} (run `make lock`)"
        )


def test_environment_is_the_lock():
    """What `pip freeze` lists equals the lock the Makefile installed from (set by `make test`/`make test-compat`)."""
    lock = os.environ.get("CHORD_LOCK")
    if not lock:
        pytest.skip("CHORD_LOCK is not set: `make test` and `make test-compat` set it to the lock they installed")
    versions = locked_versions(REPO_ROOT / lock, {**default_environment(), "extra": ""})
    drifted = []
    for distribution in metadata.distributions():
        name = canonicalize_name(distribution.metadata["Name"])
        if name in UNLOCKED:
            continue
        installed = Version(distribution.version)
        if name not in versions:
            drifted.append(f"{name}=={installed} (not in the lock)")
        elif Version(installed.public) != versions[name]:
            drifted.append(f"{name}=={installed} (the lock: {versions[name]})")
    assert not drifted, f"the environment is not {lock}: " + ", ".join(sorted(drifted))
