"""The repository deploys unchanged as a Hugging Face Space: metadata in README.md, dependencies in requirements."""

from __future__ import annotations

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

REPO_ROOT = Path(__file__).resolve().parents[1]


def _requirements() -> list[str]:
    lines = (REPO_ROOT / "requirements.txt").read_text().splitlines()
    return [line.strip() for line in lines if line.strip() and not line.lstrip().startswith("#")]


def test_space_metadata():
    from huggingface_hub import metadata_load

    metadata = metadata_load(REPO_ROOT / "README.md")
    assert metadata["sdk"] == "gradio" and (REPO_ROOT / metadata["app_file"]).is_file()
    assert metadata["license"] == "apache-2.0" and str(metadata["python_version"]).startswith("3.")
    assert len(metadata["short_description"]) <= 60  # the hub's limit
    assert "Ubisoft/ubisoft-laforge-chord" in metadata["models"]
    gradio = pytest.importorskip("gradio")
    assert metadata["sdk_version"] == gradio.__version__, "declare the Gradio version the tests ran on"


def test_requirements_are_the_pyproject_dependencies():
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    assert _requirements() == project["dependencies"]
    assert not any(line.startswith("gradio") for line in _requirements())  # the Space's sdk_version provides it
