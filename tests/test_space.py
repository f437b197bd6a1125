"""The repository deploys unchanged as a Hugging Face Space: metadata in README.md, dependencies in requirements.txt,
both following the default lock (constraints/default.txt), not whatever happens to be installed."""

from __future__ import annotations

from pathlib import Path

import pytest
from lock_support import PLATFORMS, locked_versions
from packaging.markers import Marker

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LOCK = "constraints/default.txt"


def _requirement_lines() -> list[str]:
    lines = (REPO_ROOT / "requirements.txt").read_text().splitlines()
    return [line.strip() for line in lines if line.strip() and not line.lstrip().startswith("#")]


def _requirements() -> list[str]:
    return [line for line in _requirement_lines() if not line.startswith("-")]


def _space_metadata() -> dict:
    from huggingface_hub import metadata_load

    return metadata_load(REPO_ROOT / "README.md")


def test_space_metadata():
    metadata = _space_metadata()
    assert metadata["sdk"] == "gradio" and (REPO_ROOT / metadata["app_file"]).is_file()
    assert metadata["license"] == "apache-2.0" and str(metadata["python_version"]).startswith("3.")
    assert len(metadata["short_description"]) <= 60  # the hub's limit
    assert "Ubisoft/ubisoft-laforge-chord" in metadata["models"]


def test_space_gradio_is_the_default_lock():
    metadata = _space_metadata()
    python = str(metadata["python_version"])
    environment = {"python_version": python, "python_full_version": f"{python}.0", **PLATFORMS[0], "extra": ""}
    gradio = locked_versions(REPO_ROOT / DEFAULT_LOCK, environment)["gradio"]
    assert str(metadata["sdk_version"]) == str(gradio), f"sdk_version must be the gradio of {DEFAULT_LOCK}"
    assert Marker(f"python_version == '{python}'").evaluate(environment)


def test_requirements_are_the_pyproject_dependencies():
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    assert _requirements() == project["dependencies"]
    assert not any(line.startswith("gradio") for line in _requirements())  # the Space's sdk_version provides it


def test_requirements_install_from_the_default_lock():
    assert [line for line in _requirement_lines() if line.startswith("-")] == [f"-c {DEFAULT_LOCK}"]
